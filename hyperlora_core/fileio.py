"""The one way every writer in the package puts a file down, and the one JSON reader (docs/design.md §6).

``atomic_write`` gives readers the guarantee the resume logic relies on: a final name only ever holds a
complete file. The bytes go to a hidden sibling ``.<name>.tmp-<uuid4hex>`` first (unique, so two writers
never share a temporary file) and are then moved onto the final name — a rename on local disks, a
copy-and-delete on object stores, where the final object still appears only once complete. A writer
killed midway leaves at most a temporary file, which listings skip (``is_temporary``).

Paths and fsspec URLs (``s3://…``, ``memory://…``) are both accepted.
"""
from __future__ import annotations

import json
import os
import uuid
from typing import IO, Any, Callable, Union

import fsspec

from .errors import InputError

PathOrUrl = Union[str, "os.PathLike[str]"]
TMP_MARK = ".tmp-"


def filesystem(url: PathOrUrl) -> tuple[fsspec.AbstractFileSystem, str]:
    """(filesystem, path inside it) for a local path or an fsspec URL; InputError for an unknown protocol."""
    try:
        fs, path = fsspec.core.url_to_fs(os.fspath(url))
    except (ValueError, ImportError) as exc:  # unknown protocol, or its package is not installed
        raise InputError(os.fspath(url), "unsupported URL", expected="a local path or an fsspec URL",
                         found=str(exc)) from None
    return fs, path.rstrip("/") or "/"


def is_temporary(name: str) -> bool:
    """Whether a file name (no folder) is an unfinished write of :func:`atomic_write`."""
    return name.startswith(".") and TMP_MARK in name


def atomic_write(url: PathOrUrl, data: bytes | Callable[[IO[bytes]], None], *, problem: str = "cannot write") -> str:
    """Write ``data`` (bytes, or a function that writes into an open binary file) to ``url`` atomically.

    Parent folders are created. Failures raise :class:`InputError` naming ``url`` with ``problem`` (the
    temporary file is removed first). Returns ``url`` as a string.
    """
    shown = os.fspath(url)
    fs, path = filesystem(url)
    parent, _, name = path.rpartition("/")
    tmp = f"{parent}/.{name}{TMP_MARK}{uuid.uuid4().hex}" if parent else f".{name}{TMP_MARK}{uuid.uuid4().hex}"
    try:
        if parent:
            fs.makedirs(parent, exist_ok=True)
        with fs.open(tmp, "wb") as f:
            if isinstance(data, (bytes, bytearray, memoryview)):
                f.write(data)
            else:
                data(f)
        fs.mv(tmp, path)
    except BaseException as exc:
        try:
            if fs.exists(tmp):
                fs.rm(tmp)
        except OSError:
            pass  # the original error is the one worth reporting; listings skip a stray temporary file
        if isinstance(exc, Exception) and not isinstance(exc, InputError):
            raise InputError(shown, problem, expected="a writable location",
                             found=f"{type(exc).__name__}: {exc}") from None
        raise
    return shown


def json_bytes(doc: Any) -> bytes:
    """The canonical text every JSON file of a run is written as (sorted keys, one-space indent, newline)."""
    return (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode("utf-8")


def write_json(url: PathOrUrl, doc: Any, *, problem: str = "cannot write") -> str:
    return atomic_write(url, json_bytes(doc), problem=problem)


def read_json(url: PathOrUrl, *, what: str = "a JSON file", missing_ok: bool = True) -> Any:
    """The parsed JSON at ``url``; None when it does not exist (an InputError when ``missing_ok`` is False).

    An unreadable or malformed file raises :class:`InputError` naming it, with ``what`` as the expectation.
    """
    shown = os.fspath(url)
    fs, path = filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        if missing_ok:
            return None
        raise InputError(shown, "missing file", expected=what, found="no file") from None
    except IsADirectoryError:
        raise InputError(shown, "unreadable JSON", expected=what, found="a folder") from None
    except OSError as exc:
        raise InputError(shown, "unreadable JSON", expected=what, found=f"{type(exc).__name__}: {exc}") from None
    try:
        return json.loads(raw.decode("utf-8-sig"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(shown, "unreadable JSON", expected=what, found=f"{type(exc).__name__}: {exc}") from None


def write_text(url: PathOrUrl, text: str, *, problem: str = "cannot write") -> str:
    return atomic_write(url, text.encode("utf-8"), problem=problem)


def npy_bytes(array) -> bytes:
    """``array`` as the bytes of a ``.npy`` file (never pickled)."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    return buf.getvalue()


def npz_bytes(**arrays) -> bytes:
    """Named arrays as the bytes of an uncompressed ``.npz`` file (never pickled: object arrays are refused)."""
    import io

    import numpy as np

    for name, value in arrays.items():
        if np.asarray(value).dtype == object:
            raise ValueError(f"npz_bytes: {name} is an object array, which would need pickling")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def save_image(image, url: PathOrUrl, **params) -> str:
    """Write a PIL image atomically; the format follows the file suffix (``params`` go to ``Image.save``)."""
    import io

    from PIL import Image

    suffix = os.fspath(url).rsplit(".", 1)[-1].lower()
    fmt = Image.registered_extensions().get(f".{suffix}")
    if fmt is None:
        raise ValueError(f"save_image: {os.fspath(url)}: unknown image suffix .{suffix}")
    buf = io.BytesIO()
    image.save(buf, format=fmt, **params)
    return atomic_write(url, buf.getvalue())
