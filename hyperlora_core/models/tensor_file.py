"""Our own weight files: ``<name>.safetensors`` + ``<name>.json`` (kind, sha256 of the safetensors bytes,
format, and the writer's config), written atomically and hash-checked on load.

Shared by the model bundle (:mod:`.checkpoint` ``save_model`` / ``load_model``) and the evaluation
models (style classifier, text-motion evaluator). Nothing here knows a model class.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Mapping

import torch
import torch.nn as nn

from hyperlora_core import fileio
from hyperlora_core.errors import InputError
from hyperlora_core.fileio import atomic_write

__all__ = ["file_sha256", "state_bytes", "state_sha256", "tensor_file_paths", "save_tensor_file",
           "load_tensor_file", "read_json"]


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def state_bytes(tensors: Mapping[str, torch.Tensor] | nn.Module) -> bytes:
    """The safetensors serialisation of a module's state dict (or a tensor dict), without metadata, so
    equal weights always give equal bytes and hence equal hashes."""
    from safetensors.torch import save

    if isinstance(tensors, nn.Module):
        tensors = tensors.state_dict()
    return save({k: v.detach().to("cpu").contiguous() for k, v in tensors.items()})


def state_sha256(tensors: Mapping[str, torch.Tensor] | nn.Module) -> str:
    """sha256 of :func:`state_bytes` -- what :func:`save_model` records for the file it writes."""
    return hashlib.sha256(state_bytes(tensors)).hexdigest()


def _write_atomic(path: Path, data: bytes) -> None:
    atomic_write(path, data)


# The entries save_tensor_file writes itself; the caller's doc supplies everything else (config, ...).
_TENSOR_FILE_KEYS = ("kind", "sha256", "format")


def tensor_file_paths(directory: str | os.PathLike, name: str) -> tuple[Path, Path]:
    """``(<directory>/<name>.json, <directory>/<name>.safetensors)``, the pair :func:`save_tensor_file` writes."""
    d = Path(directory)
    return d / f"{name}.json", d / f"{name}.safetensors"


def save_tensor_file(directory: str | os.PathLike, name: str, kind: str, tensors: Mapping[str, torch.Tensor],
                     doc: Mapping[str, Any]) -> str:
    """Write ``<name>.safetensors`` (``tensors``, see :func:`state_bytes`) and ``<name>.json`` (``doc`` plus
    ``kind``, ``sha256`` of the safetensors bytes and ``format`` 1; sorted keys, indent 2), each atomically,
    the weights first; return the sha256. ``doc`` (config and whatever else the reader needs) must be
    JSON-serialisable and must not hold ``kind``, ``sha256`` or ``format``."""
    clash = [k for k in _TENSOR_FILE_KEYS if k in doc]
    if clash:
        raise ValueError(f"save_tensor_file({name!r}): doc must not set {clash}; they are written here")
    data = state_bytes(tensors)
    digest = hashlib.sha256(data).hexdigest()
    meta_path, weights = tensor_file_paths(directory, name)
    meta_path.parent.mkdir(parents=True, exist_ok=True)
    meta = {**doc, "kind": kind, "sha256": digest, "format": 1}
    _write_atomic(weights, data)
    _write_atomic(meta_path, (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode("utf-8"))
    return digest


def _read_tensor_doc(directory: str | os.PathLike, name: str, what: str, writer: str) -> Any:
    """Both files of the pair must exist; the parsed JSON (any JSON value: the caller checks the kind)."""
    meta_path, weights = tensor_file_paths(directory, name)
    for p in (meta_path, weights):
        if not p.is_file():
            raise InputError(str(p), f"{what} file not found", expected=f"a file written by {writer}",
                             found="no such file")
    return read_json(meta_path, f"unreadable {what} JSON")


def _check_tensor_hash(weights: Path, meta: Mapping[str, Any]) -> None:
    digest = file_sha256(weights)
    if meta.get("sha256") != digest:
        raise InputError(str(weights), "weights do not match the hash recorded beside them", field="sha256",
                         expected=str(meta.get("sha256")), found=digest)


def _read_safetensors(weights: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    try:
        return load_file(str(weights))
    except Exception as e:  # truncated or corrupt file: say which, not a safetensors traceback
        raise InputError(str(weights), "unreadable safetensors file", expected="a complete safetensors file",
                         found=f"{type(e).__name__}: {e}") from None


def load_tensor_file(directory: str | os.PathLike, name: str, kind: str, *, what: str = "model",
                     writer: str = "save_tensor_file", kind_problem: str = "wrong model kind"
                     ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read what :func:`save_tensor_file` wrote: ``(tensors, doc)``, ``doc`` being the whole JSON object
    (``kind``, ``sha256`` and ``format`` included).

    Checked in this order, each failure an InputError naming the file: both files exist
    (``"<what> file not found"``, expected ``"a file written by <writer>"``); the JSON parses
    (``"unreadable <what> JSON"``); it is an object whose ``kind`` is ``kind`` (``kind_problem``, field
    ``kind``); the safetensors bytes hash to the recorded ``sha256`` (field ``sha256``); the safetensors
    file parses. What the tensors must hold is the caller's to check."""
    meta_path, weights = tensor_file_paths(directory, name)
    meta = _read_tensor_doc(directory, name, what, writer)
    if not isinstance(meta, dict) or meta.get("kind") != kind:
        raise InputError(str(meta_path), kind_problem, field="kind", expected=repr(kind),
                         found=repr(meta.get("kind") if isinstance(meta, dict) else type(meta).__name__))
    _check_tensor_hash(weights, meta)
    return _read_safetensors(weights), meta


def read_json(path: Path, problem: str):
    """Parse a JSON file, or raise an InputError naming it (``problem`` says which file it was meant to be)."""
    try:
        return fileio.read_json(path, what="a JSON object", missing_ok=False)
    except InputError as e:
        raise InputError(str(path), problem, expected=e.expected, found=e.found) from None
