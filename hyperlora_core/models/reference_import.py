"""A model bundle from the reference's released files (docs/real_data.md §2).

The released SALAD VAE and denoiser (``net_best_fid.tar``), the HyperLoRA adapter (the training
loop's flat dict of trainable parameters) and the backbone's feature Mean/Std become one
:class:`~hyperlora_core.models.bundle.ModelBundle` directory that every job takes as ``--weights``.
Each file is read by the real-checkpoint loaders of :mod:`.checkpoint` (``weights_only=True``, strict
key and shape checks), so a wrong or missing file is refused naming it and the key.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..motion.skeleton import FEATURE_DIM
from .bundle import ModelBundle
from .checkpoint import load_hyperlora_adapter, load_salad_checkpoint
from .config import ModelConfig

__all__ = ["ReferenceFiles", "bundle_from_reference"]


@dataclass(frozen=True)
class ReferenceFiles:
    """Paths of the released files; :meth:`under` fills them from the reference repository's layout
    (``configs/ours.yaml``, ``docs/ASSETS.md`` of junhyukjeon/style-salad)."""

    vae: Path
    denoiser: Path
    adapter: Path
    mean: Path
    std: Path

    @classmethod
    def under(cls, root: str | os.PathLike, **overrides: str | os.PathLike | None) -> "ReferenceFiles":
        r = Path(root)
        meta = r / "checkpoints/t2m/Comp_v6_KLD005/meta"
        paths = {
            "vae": r / "checkpoints/t2m/t2m_vae_gelu/model/net_best_fid.tar",
            "denoiser": r / "checkpoints/t2m/t2m_denoiser_vpred_vaegelu/model/net_best_fid.tar",
            "adapter": r / "checkpoints/t2sm/ours/epoch_0100.ckpt",
            "mean": meta / "mean.npy",
            "std": meta / "std.npy",
        }
        for name, value in overrides.items():
            if value is not None:
                paths[name] = Path(value)
        return cls(**paths)

    def missing(self) -> list[tuple[str, Path]]:
        return [(f.name, getattr(self, f.name)) for f in fields(self) if not getattr(self, f.name).is_file()]


def _stat(path: Path, name: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:  # an object array would need unpickling: refused
        raise InputError(str(path), "unreadable feature statistics", field=name,
                         expected=f"a numeric ({FEATURE_DIM},) .npy array", found=str(exc)) from None
    if arr.shape != (FEATURE_DIM,) or not np.issubdtype(arr.dtype, np.number):
        raise InputError(str(path), "wrong feature statistics", field=name,
                         expected=f"a numeric ({FEATURE_DIM},) array", found=f"{arr.dtype} {arr.shape}")
    if not np.isfinite(arr).all() or (name == "std" and (arr <= 0).any()):
        raise InputError(str(path), "wrong feature statistics", field=name,
                         expected="finite values" + (", all > 0" if name == "std" else ""),
                         found="non-finite or non-positive entries")
    return arr.astype(np.float32)


def bundle_from_reference(files: ReferenceFiles, cfg: ModelConfig | None = None) -> ModelBundle:
    """Load the five released files into a bundle with the sizes of ``cfg`` (default
    :meth:`ModelConfig.salad`, the paper's; its ``diffusion`` section is SALAD's schedule)."""
    cfg = cfg or ModelConfig.salad()
    absent = files.missing()
    if absent:
        name, path = absent[0]
        raise InputError(str(path), "missing reference file", field=name, expected="an existing file",
                         found="nothing at that path" + (f" (and {len(absent) - 1} more missing)" if len(absent) > 1 else ""))
    vae = load_salad_checkpoint(files.vae, "vae", cfg.vae)
    denoiser = load_salad_checkpoint(files.denoiser, "denoiser", cfg.denoiser)
    style_encoder, hyperlora = load_hyperlora_adapter(files.adapter, cfg)
    mean, std = _stat(files.mean, "mean"), _stat(files.std, "std")
    return ModelBundle(cfg, vae, denoiser, style_encoder, hyperlora, mean, std).eval()
