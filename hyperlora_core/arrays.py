"""Validation shared by every reader: load a ``.npy`` safely and check motion arrays.

Every reader funnels user files through these functions so that a bad file is rejected the same way
everywhere, with an :class:`~hyperlora_core.errors.InputError` that names the file and the problem.
The ``problem`` strings are short fixed phrases (the ``PROBLEM_*`` constants) because
:class:`~hyperlora_core.data.report.ReadReport` counts skipped files per problem kind.
"""
from __future__ import annotations

import os
import re
from typing import IO, Union

import numpy as np

from .errors import InputError
from .motion.skeleton import FEATURE_DIM, MIN_FRAMES, NUM_JOINTS

PathLike = Union[str, os.PathLike]

PROBLEM_UNREADABLE = "unreadable file"
PROBLEM_MISSING = "missing file"
PROBLEM_SHAPE = "wrong shape"
PROBLEM_DTYPE = "wrong dtype"
PROBLEM_NON_FINITE = "non-finite values"
PROBLEM_TOO_SHORT = "too few frames"
PROBLEM_TOO_LONG = "too many frames"
PROBLEM_BAD_NAME = "unsafe name"

_SAFE_CHARS = re.compile(r"[^A-Za-z0-9._-]")


def load_npy(path: PathLike | IO[bytes], source: str | None = None) -> np.ndarray:
    """Load one ``.npy`` array without ever unpickling (``allow_pickle=False``).

    ``path`` is a local path or an open binary file (e.g. from ``fsspec.open``); ``source`` names
    it in errors when a file object is given. Any failure of numpy (missing file, truncated data,
    pickled object arrays, an ``.npz`` archive, non-numeric dtype) becomes an ``InputError`` naming
    the file, so a corrupt file in a folder of thousands can be found from the message alone.
    """
    name = str(source if source is not None else getattr(path, "path", None) or path)
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(name, PROBLEM_MISSING) from None
    except (ValueError, OSError, EOFError) as exc:
        # numpy reports pickled payloads, bad magic and truncation all as ValueError/OSError.
        raise InputError(name, PROBLEM_UNREADABLE, expected="a plain numeric .npy array",
                         found=str(exc).split(". ")[0]) from None
    if not isinstance(arr, np.ndarray):
        # np.load returns an NpzFile for .npz archives; close it so the handle is not leaked.
        close = getattr(arr, "close", None)
        if close is not None:
            close()
        raise InputError(name, PROBLEM_UNREADABLE, expected="a .npy array", found="an .npz archive")
    if arr.dtype.kind not in "fiu":
        raise InputError(name, PROBLEM_DTYPE, expected="real numbers (float or int)", found=str(arr.dtype))
    return arr


def _as_float32(arr: np.ndarray, source: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fiu":
        raise InputError(source, PROBLEM_DTYPE, expected="real numbers (float or int)", found=str(arr.dtype))
    # Casting after the dtype check: float64 values beyond float32 range turn into inf here and
    # are then caught by the finiteness check instead of silently poisoning training.
    with np.errstate(over="ignore"):
        return np.ascontiguousarray(arr, dtype=np.float32)


def _check_finite(arr: np.ndarray, source: str) -> None:
    bad = ~np.isfinite(arr)
    if not bad.any():
        return
    n_nan = int(np.isnan(arr).sum())
    n_inf = int(bad.sum()) - n_nan
    first = int(np.argmax(bad.reshape(len(arr), -1).any(axis=1)))
    raise InputError(source, PROBLEM_NON_FINITE, expected="finite numbers",
                     found=f"{n_nan} NaN and {n_inf} inf values, first in frame {first}")


def _check_length(n: int, source: str, min_frames: int, max_frames: int | None) -> None:
    if n < min_frames:
        raise InputError(source, PROBLEM_TOO_SHORT, expected=f"at least {min_frames} frames", found=f"{n}")
    if max_frames is not None and n >= max_frames:
        raise InputError(source, PROBLEM_TOO_LONG, expected=f"fewer than {max_frames} frames", found=f"{n}")


def check_features(arr: np.ndarray, source: str, *, min_frames: int = MIN_FRAMES,
                   max_frames: int | None = None) -> np.ndarray:
    """Return ``arr`` as a C-contiguous float32 ``(T, 263)`` array, or raise ``InputError``.

    Checks, in this order: shape ``(T, 263)``, real dtype, finite values (counting NaN and inf and
    naming the first bad frame), ``min_frames <= T`` and, when ``max_frames`` is given,
    ``T < max_frames`` (HumanML3D keeps clips shorter than 200 frames, so the bound is exclusive).
    """
    arr = np.asarray(arr)
    if arr.ndim != 2 or arr.shape[1] != FEATURE_DIM:
        raise InputError(source, PROBLEM_SHAPE, expected=f"(T, {FEATURE_DIM}) features", found=str(arr.shape))
    out = _as_float32(arr, source)
    _check_finite(out, source)
    _check_length(len(out), source, min_frames, max_frames)
    return out


def check_joints(arr: np.ndarray, source: str, *, min_frames: int = MIN_FRAMES,
                 max_frames: int | None = None) -> np.ndarray:
    """Return ``arr`` as a C-contiguous float32 ``(T, 22, 3)`` array, or raise ``InputError``.

    Same checks as :func:`check_features`. Joints that will be turned into features lose one
    frame in the conversion, so callers pass ``min_frames + 1`` there.
    """
    arr = np.asarray(arr)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise InputError(source, PROBLEM_SHAPE, expected=f"(T, {NUM_JOINTS}, 3) joints", found=str(arr.shape))
    out = _as_float32(arr, source)
    _check_finite(out, source)
    _check_length(len(out), source, min_frames, max_frames)
    return out


def classify_clip_array(arr: np.ndarray, source: str = "<array>") -> str:
    """``"features"`` for a ``(T, 263)`` array, ``"joints"`` for ``(T, 22, 3)``; ``InputError`` otherwise.

    Only the shape is looked at, which is what tells the two apart in a folder of mixed ``.npy`` files.
    """
    shape = np.shape(arr)
    if len(shape) == 2 and shape[1] == FEATURE_DIM:
        return "features"
    if len(shape) == 3 and shape[1:] == (NUM_JOINTS, 3):
        return "joints"
    raise InputError(source, PROBLEM_SHAPE,
                     expected=f"features (T, {FEATURE_DIM}) or joints (T, {NUM_JOINTS}, 3)", found=str(shape))


def safe_name(name: object) -> str:
    """A file-name-safe version of an id: keeps ``[A-Za-z0-9._-]``, replaces anything else by ``_``.

    Ids come from user files (split lists, Parquet rows) and end up as file names, so a path
    separator or ``..`` in them must never reach the filesystem. Empty names and names that are
    only ``.`` or ``..`` (before or after replacement) are refused with an ``InputError``.
    """
    text = str(name)
    cleaned = _SAFE_CHARS.sub("_", text)
    if cleaned in ("", ".", ".."):
        raise InputError(repr(text), PROBLEM_BAD_NAME, expected="a non-empty name other than '.' or '..'",
                         found=repr(text))
    return cleaned


def is_safe_id(name: str) -> bool:
    """True when ``name`` can be used as a file stem as is (``safe_name(name) == name``)."""
    return bool(name) and name not in (".", "..") and _SAFE_CHARS.search(name) is None
