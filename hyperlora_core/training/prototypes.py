"""The style prototypes of a trained bundle, from the adapter's training clips (models/prototypes.py;
docs/design.md, "The reference-fit gate").

The clips are the ones the adapter's style data holds (training/data.py ``StyleSet``): every clip of at least
``MIN_FRAMES`` of a style that the recipe did not keep out, with at least two such clips; blends and other extra
folders are not read, since a blend is not a style a user hands in.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from ..data.style100 import Style100
from ..diffusion.generate import encode_style_refs
from ..models.prototypes import DEFAULT_QUANTILE, StylePrototypes
from .data import MIN_FRAMES

__all__ = ["training_style_prototypes"]


@torch.no_grad()
def training_style_prototypes(bundle, style_dir: str | Path, kept_out: Sequence[str] = (),
                              quantile: float = DEFAULT_QUANTILE, batch: int = 64,
                              log: Callable[[str], None] | None = None) -> StylePrototypes:
    """Prototypes and threshold of ``bundle``'s f_θ over the training clips of ``style_dir`` (a 100STYLE layout),
    leaving out the styles in ``kept_out`` (the unseen and held-out styles of the recipe)."""
    excluded = set(kept_out)
    by: dict[str, list[np.ndarray]] = {}
    for clip in Style100(style_dir):
        if clip.style in excluded or clip.length < MIN_FRAMES:
            continue
        by.setdefault(clip.style, []).append(clip.features)
    feats, labels = [], []
    for style in sorted(by):
        if len(by[style]) >= 2:
            feats += by[style]
            labels += [style] * len(by[style])
    if not feats:
        raise ValueError(f"{style_dir}: no training style with two usable clips for the style prototypes")
    bundle.style_encoder.eval()
    bundle.vae.eval()
    emb = torch.cat([encode_style_refs(bundle, feats[i:i + batch]).cpu() for i in range(0, len(feats), batch)])
    protos = StylePrototypes.from_embeddings(emb, labels, quantile)
    if log is not None:
        log(f"style prototypes: {len(protos.names)} styles from {len(feats)} clips; a reference is inside a trained "
            f"style at cosine >= {protos.threshold:.4f} (the {quantile:g} quantile of the clips' leave-one-out cosine)")
    return protos
