"""StylePrototypes: where the styles f_ψ was trained on lie in f_θ's embedding, so that a sampler can tell a
reference inside them from one outside (docs/design.md, "The reference-fit gate").

SupCon (the paper's Sec. 4.2, Eq. 9) gathers f_θ's embeddings of one style together and pushes the styles apart; f_ψ
is fitted only at those clusters. A style's prototype is the normalised mean of its training clips' unit embeddings.
A reference is *inside* when its cosine to the nearest prototype is at least ``threshold``, a quantile of the training
clips' own leave-one-out cosines (each clip against its style's prototype made without it), so the threshold says how
far a new clip of a trained style falls from its cluster, measured on the training data alone.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from hyperlora_core.errors import InputError

from .tensor_file import load_tensor_file, save_tensor_file

__all__ = ["StylePrototypes", "PROTOTYPES_FILE", "DEFAULT_QUANTILE"]

PROTOTYPES_FILE = "style_prototypes"
# About 1 in 20 new clips of a trained style is counted outside (docs/fidelity/gate_rule.md fixed it before reading).
DEFAULT_QUANTILE = 0.05


def _unit(x: torch.Tensor) -> torch.Tensor:
    return x / x.norm(dim=-1, keepdim=True).clamp_min(1e-12)


@dataclasses.dataclass(frozen=True)
class StylePrototypes:
    """``names`` (K styles), ``vectors [K, S]`` (unit rows), ``threshold`` (a cosine) and the ``quantile`` it was
    taken at."""

    names: tuple[str, ...]
    vectors: torch.Tensor
    threshold: float
    quantile: float

    def __post_init__(self) -> None:
        v = self.vectors
        if v.ndim != 2 or v.shape[0] != len(self.names) or v.shape[0] < 1:
            raise ValueError(f"StylePrototypes.vectors: expected [K, S] with K = {len(self.names)} names, found "
                             f"{tuple(v.shape)}")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"StylePrototypes.names: a style is named twice in {list(self.names)}")
        if not -1.0 <= float(self.threshold) <= 1.0 or not 0.0 <= float(self.quantile) <= 1.0:
            raise ValueError(f"StylePrototypes: expected a cosine threshold in [-1, 1] and a quantile in [0, 1], "
                             f"found {self.threshold!r} and {self.quantile!r}")

    @classmethod
    def from_embeddings(cls, embeddings: torch.Tensor | np.ndarray, labels: Sequence[str],
                        quantile: float = DEFAULT_QUANTILE) -> "StylePrototypes":
        """Prototypes of the styles in ``labels`` from their clips' f_θ ``embeddings [N, S]``, and the threshold at
        ``quantile`` of each clip's leave-one-out nearest-prototype cosine. A style with one clip has a prototype
        but adds no cosine to the threshold."""
        e = _unit(torch.as_tensor(np.asarray(embeddings), dtype=torch.float64))
        labels = [str(x) for x in labels]
        if e.ndim != 2 or e.shape[0] != len(labels):
            raise ValueError(f"StylePrototypes.from_embeddings: {len(labels)} labels for embeddings of shape "
                             f"{tuple(e.shape)}")
        names = tuple(sorted(set(labels)))
        idx = torch.tensor([names.index(x) for x in labels])
        sums = torch.zeros(len(names), e.shape[1], dtype=torch.float64).index_add_(0, idx, e)
        counts = torch.bincount(idx, minlength=len(names))
        protos = _unit(sums)
        best = []
        for i in range(e.shape[0]):
            own = int(idx[i])
            if counts[own] < 2:  # no other clip of its style to stand in for a new one
                continue
            cos = protos @ e[i]
            cos[own] = _unit(sums[own] - e[i]) @ e[i]  # its style's prototype without it: a new clip's view
            best.append(float(cos.max()))
        if not best:
            raise ValueError("StylePrototypes.from_embeddings: needs a style with at least two clips")
        return cls(names, protos.float(), float(np.quantile(best, quantile)), float(quantile))

    def nearest(self, embeddings: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(index of the nearest prototype [N], its cosine [N]) for ``embeddings [N, S]``."""
        if embeddings.ndim != 2 or embeddings.shape[1] != self.vectors.shape[1]:
            raise ValueError(f"StylePrototypes.nearest: expected embeddings [N, {self.vectors.shape[1]}], found "
                             f"{tuple(embeddings.shape)}")
        cos = _unit(embeddings.detach().float().cpu()) @ self.vectors.T
        best, which = cos.max(dim=1)
        return which, best

    def inside(self, embeddings: torch.Tensor) -> torch.Tensor:
        """[N] bool: the reference lies inside a trained style's cluster (nearest cosine ≥ threshold)."""
        return self.nearest(embeddings)[1] >= self.threshold

    # ---- file -------------------------------------------------------------------------------------

    def tensors(self) -> dict[str, torch.Tensor]:
        """What the bundle hashes: the vectors and the threshold (the names only label them)."""
        return {"vectors": self.vectors.float().contiguous(),
                "threshold": torch.tensor(float(self.threshold), dtype=torch.float64),
                "quantile": torch.tensor(float(self.quantile), dtype=torch.float64)}

    def save(self, directory: str | os.PathLike) -> str:
        """Write ``style_prototypes.safetensors`` / ``.json`` into ``directory``; returns the tensors' sha256."""
        return save_tensor_file(directory, PROTOTYPES_FILE, PROTOTYPES_FILE, self.tensors(),
                                {"names": list(self.names)})

    @classmethod
    def load(cls, directory: str | os.PathLike) -> "StylePrototypes":
        tensors, doc = load_tensor_file(directory, PROTOTYPES_FILE, PROTOTYPES_FILE, what="style prototypes",
                                        writer="StylePrototypes.save", kind_problem="not a style prototypes file")
        where = str(Path(directory) / f"{PROTOTYPES_FILE}.json")
        names = doc.get("names")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise InputError(where, "unreadable style prototypes", field="names", expected="a list of style names",
                             found=type(names).__name__)
        missing = [k for k in ("vectors", "threshold", "quantile") if k not in tensors]
        if missing:
            raise InputError(where.replace(".json", ".safetensors"), "unreadable style prototypes", field=missing[0],
                             expected="vectors, threshold and quantile", found=", ".join(sorted(tensors)))
        try:
            return cls(tuple(names), tensors["vectors"].float(), float(tensors["threshold"]),
                       float(tensors["quantile"]))
        except ValueError as exc:
            raise InputError(where, "unusable style prototypes", found=str(exc)) from None
