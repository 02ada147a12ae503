"""Content-addressed safetensors cache on any fsspec filesystem (docs/design.md §5 step 2).

Precomputed text features and style entries (embedding + per-step FiLM tables) are stored as
``<root>/<kind>/<key>.safetensors``, where the key hashes the model bundle's content hash with the
input it was computed from, so a rerun or a second job with the same models reuses them and a
changed model can never read a stale entry. Entries are written to a temporary name and moved into
place, so a killed writer never leaves a half entry under the final name.
"""
from __future__ import annotations

import hashlib
from typing import Mapping, Sequence

import fsspec
import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from ..errors import InputError
from ..fileio import atomic_write

TEXT = "text"
STYLE = "style"


def _digest(*parts: bytes | str) -> str:
    h = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()[:32]


def text_key(model_hash: str, texts: Sequence[str]) -> str:
    """Key of one chunk of prompt texts under one model bundle."""
    return _digest("text", model_hash, *[str(t) for t in texts])


def style_key(model_hash: str, features: np.ndarray, steps: int, steps_offset: int) -> str:
    """Key of one style reference's entry: its features' bytes and the sampler timesteps of its FiLM tables."""
    arr = np.ascontiguousarray(features, dtype=np.float32)
    return _digest("style", model_hash, str(arr.shape), arr.tobytes(), f"{steps}/{steps_offset}")


class TensorCache:
    """``put``/``get``/``has`` of named-tensor entries under ``root`` (a local path or URL)."""

    def __init__(self, root: str):
        self.root = str(root).rstrip("/")
        self.fs, self._path = fsspec.core.url_to_fs(self.root)

    def url(self, kind: str, key: str) -> str:
        return f"{self.root}/{kind}/{key}.safetensors"

    def _fs_path(self, kind: str, key: str) -> str:
        return f"{self._path.rstrip('/')}/{kind}/{key}.safetensors"

    def has(self, kind: str, key: str) -> bool:
        return self.fs.exists(self._fs_path(kind, key))

    def put(self, kind: str, key: str, tensors: Mapping[str, torch.Tensor],
            metadata: Mapping[str, str] | None = None) -> str:
        data = st_save({k: v.detach().cpu().contiguous() for k, v in tensors.items()},
                       metadata={k: str(v) for k, v in (metadata or {}).items()})
        atomic_write(self.url(kind, key), data, problem="cannot write cache entry")
        return self.url(kind, key)

    def get(self, kind: str, key: str) -> dict[str, torch.Tensor]:
        url = self.url(kind, key)
        try:
            with self.fs.open(self._fs_path(kind, key), "rb") as f:
                data = f.read()
        except FileNotFoundError:
            raise InputError(url, "missing cache entry", expected="an entry written by the precompute stage",
                             found="no file") from None
        try:
            return st_load(data)
        except (SafetensorError, ValueError, RuntimeError) as exc:
            raise InputError(url, "unreadable cache entry", expected="a safetensors file", found=str(exc)) from None
