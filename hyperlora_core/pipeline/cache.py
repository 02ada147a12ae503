"""Content-addressed safetensors cache on any fsspec filesystem (docs/design.md §5 step 2).

Precomputed text features and style entries (embedding + per-step FiLM tables) are stored as
``<root>/<kind>/<key>.safetensors``, where the key hashes the model bundle's content hash with the
input it was computed from, so a rerun or a second job with the same models reuses them and a
changed model can never read a stale entry. Entries are written to a temporary name and moved into
place, so a killed writer never leaves a half entry under the final name, and each carries the sha256 of
its tensors in its metadata: ``get`` refuses an entry whose bytes changed since (safetensors itself checks
only the header), and :meth:`TensorCache.valid` — what precompute asks before reusing one — says no, so
the next run recomputes it.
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
from ..diffusion.reference_fit import fit_prompt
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


def style_key(model_hash: str, features: np.ndarray, steps: int, steps_offset: int, fit: str = "") -> str:
    """Key of one style reference's entry: its features' bytes, the sampler timesteps of its FiLM tables and, when
    its factors were fitted to it, the fit's settings (``fit``; empty for f_ψ's tables, whose keys predate it)."""
    arr = np.ascontiguousarray(features, dtype=np.float32)
    return _digest("style", model_hash, str(arr.shape), arr.tobytes(), f"{steps}/{steps_offset}",
                   *((fit,) if fit else ()))


def sampler_style_key(model_hash: str, features: np.ndarray, sampler, caption: str | None = None) -> str:
    """:func:`style_key` for the tables a ``SamplerConfig`` makes (its steps, offset and reference fit, with the
    text the fit conditions on: ``caption`` or the empty prompt, diffusion.reference_fit.fit_prompt)."""
    fit = "" if not sampler.reference_fit_steps else (
        f"fit/{sampler.reference_fit_steps}/{sampler.reference_fit_lr!r}/{sampler.reference_fit_batch}/"
        f"{sampler.reference_fit_seed}/{fit_prompt(sampler, caption)!r}"
        # the prior, the splice, the draws and the gate joined the key when set, so the fits cached before them keep theirs
        + (f"/prior/{float(sampler.reference_fit_prior)!r}" if sampler.reference_fit_prior else "")
        + (f"/until/{sampler.fitted_steps()}" if sampler.fitted_steps() < sampler.steps else "")
        + (f"/noisiest/{sampler.fit_draw_levels()}" if sampler.fit_draw_levels() < sampler.steps else "")
        + ("/gate" if sampler.reference_fit_gate else ""))
    return style_key(model_hash, features, sampler.steps, sampler.steps_offset, fit)


DIGEST_KEY = "sha256"


def tensors_digest(tensors: Mapping[str, torch.Tensor]) -> str:
    """sha256 over the entry's tensors in name order: each name, dtype, shape and raw bytes."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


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
        tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
        meta = {k: str(v) for k, v in (metadata or {}).items()}
        meta[DIGEST_KEY] = tensors_digest(tensors)
        data = st_save(tensors, metadata=meta)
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
            tensors = st_load(data)
            recorded = _metadata(data).get(DIGEST_KEY)
        except (SafetensorError, ValueError, RuntimeError) as exc:
            raise InputError(url, "unreadable cache entry", expected="a safetensors file", found=str(exc)) from None
        if recorded is None:
            raise InputError(url, "unverifiable cache entry", expected=f"a {DIGEST_KEY} of its tensors in the metadata "
                             "(entries of this version)", found="none (an older entry: the next run recomputes it)")
        found = tensors_digest(tensors)
        if found != recorded:
            raise InputError(url, "damaged cache entry", field=DIGEST_KEY, expected=recorded, found=found)
        return tensors

    def check_all(self) -> tuple[int, list[InputError], int]:
        """Every entry under the root read and verified: (entries, damaged ones, entries of older versions
        without a digest). No root: (0, [], 0)."""
        problems: list[InputError] = []
        older = 0
        n = 0
        for kind in (TEXT, STYLE):
            folder = f"{self._path.rstrip('/')}/{kind}"
            if not self.fs.exists(folder):
                continue
            for path in sorted(self.fs.ls(folder, detail=False)):
                name = path.rsplit("/", 1)[-1]
                if not name.endswith(".safetensors") or name.startswith("."):
                    continue  # a temporary file of an unfinished write
                n += 1
                try:
                    self.get(kind, name[: -len(".safetensors")])
                except InputError as err:
                    if err.problem == "unverifiable cache entry":
                        older += 1
                    else:
                        problems.append(err)
        return n, problems, older

    def valid(self, kind: str, key: str) -> bool:
        """Whether the entry exists and its tensors still match the digest written with them."""
        try:
            self.get(kind, key)
        except InputError:
            return False
        return True


def _metadata(data: bytes) -> dict[str, str]:
    """The ``__metadata__`` of a safetensors file's JSON header."""
    import json

    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n].decode("utf-8"))
    return header.get("__metadata__") or {}
