"""One clear line for a failure a user can cause, instead of a traceback (docs/design.md §5, Reliability).

A job's failure often arrives wrapped: an actor's ``OSError`` inside Ray's task error inside Ray Data's
own exception. :func:`describe` walks the chain (``__cause__``, ``__context__`` and Ray's ``cause``) to the
first error that says what went wrong for the user — an :class:`~.errors.InputError` or an ``OSError``
such as a full disk — and words it as one line. ``--debug`` (or ``HYPERLORA_DEBUG=1``) keeps the traceback.
"""
from __future__ import annotations

import errno
import os
from typing import Iterator

from .errors import InputError

DEBUG_FLAG = "--debug"
DEBUG_ENV = "HYPERLORA_DEBUG"
INTERRUPTED = ("interrupted: the shards written so far are kept (each is complete or absent); "
               "rerun the same command to finish the rest")
_HINTS = {
    errno.ENOSPC: "the disk is full: free space (or choose another --out / --cache) and rerun; finished shards are kept",
    errno.EDQUOT: "the disk quota is exhausted: free space and rerun; finished shards are kept",
    errno.EACCES: "permission denied: choose a location this user can write",
    errno.EROFS: "the filesystem is read-only: choose another --out",
}


def chain(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and every exception it wraps, outermost first, each once."""
    seen: set[int] = set()
    todo = [exc]
    while todo:
        e = todo.pop(0)
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        yield e
        todo += [getattr(e, "cause", None), e.__cause__, e.__context__]


def _user_error(exc: BaseException) -> BaseException | None:
    for e in chain(exc):
        if isinstance(e, InputError):
            return e
    for e in chain(exc):
        if isinstance(e, OSError) and e.errno is not None:
            return e
    return None


def describe(exc: BaseException) -> tuple[str, int]:
    """(one line for stderr, exit status): 2 for bad input, 1 for an environment fault or an internal error."""
    found = _user_error(exc)
    if isinstance(found, InputError):
        line = str(found)
        # An InputError that wraps an OSError (atomic_write's "cannot write") still earns the errno's hint.
        for e in chain(exc):
            if isinstance(e, OSError) and e.errno in _HINTS:
                return f"error: {line} ({_HINTS[e.errno]})", 1
        if "No space left on device" in line:  # the errno itself is lost when Ray pickles the error across processes
            return f"error: {line} ({_HINTS[errno.ENOSPC]})", 1
        return f"error: {line}", 2
    if isinstance(found, OSError):
        where = f" writing or reading {found.filename}" if found.filename else ""
        name = errno.errorcode.get(found.errno, str(found.errno))
        hint = _HINTS.get(found.errno)
        return f"error: {found.strerror or found}{where} ({name}{'; ' + hint if hint else ''})", 1
    return (f"error: internal error: {type(exc).__name__}: {exc} (a bug: rerun with {DEBUG_FLAG} for the traceback "
            f"and report it)"), 1


def debug_requested(argv: list[str]) -> bool:
    return DEBUG_FLAG in argv or os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")
