"""The corpus writer's worker processes: a spawned pool whose workers never outlive the writer.

Workers ask the kernel for SIGKILL when their parent dies (``PR_SET_PDEATHSIG``, Linux), check their
parent before every clip elsewhere, ignore Ctrl-C (the parent handles it), and are killed as soon as
the parent leaves the pool on any exception (docs/design.md §2, the embedded corpus).
"""
from __future__ import annotations

import functools
import os
import signal
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Callable


def _can_spawn() -> bool:
    """Spawned workers re-import the caller's main module: impossible when it came from stdin."""
    path = getattr(sys.modules.get("__main__"), "__file__", None)
    return path is None or os.path.exists(path)


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_parent_pid: int | None = None  # in a worker: the writer that started it


def _die_with_parent(parent: int) -> None:
    """Pool initializer: end this worker when ``parent`` (the writer) ends, whichever way it ends.

    On Linux the kernel sends SIGKILL to this process when its parent dies (``PR_SET_PDEATHSIG``);
    a parent that died before the call is caught by comparing ``getppid``. Elsewhere
    :func:`_checked_job` compares ``getppid`` before every clip. Ctrl-C is ignored here: a terminal
    sends it to the whole process group, and the parent then ends the pool itself.
    """
    global _parent_pid
    _parent_pid = parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl (an odd libc): the getppid check below and in _checked_job remains
    if os.getppid() != parent:
        os._exit(1)


def _checked_job(fn: Callable, args: tuple):
    """``fn(args)`` in a worker, unless the writer that started the worker is gone."""
    if _parent_pid is not None and os.getppid() != _parent_pid:
        os._exit(1)
    return fn(args)


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """End a pool's worker processes now (SIGKILL): their pending clips are of no use to anyone."""
    kill = getattr(pool, "kill_workers", None)  # Python 3.14+
    if kill is not None:
        kill()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            process.kill()
        except (OSError, ValueError, AttributeError):
            pass  # already gone, or not started yet


def run_jobs(jobs: list, fn, workers: int) -> list:
    """``fn`` over ``jobs`` in order, in ``workers`` spawned processes when that is possible.

    The workers never outlive this call: an exception here (Ctrl-C's KeyboardInterrupt, a failed
    clip, a SIGTERM handler that raises) kills them at once instead of waiting for the clips still
    queued, and the writer's own death kills them through the kernel (:func:`_die_with_parent`).
    """
    if workers > 1 and len(jobs) > 1 and _can_spawn():
        # spawn, not fork: the caller may be a threaded process (torch, a Ray driver).
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                   initializer=_die_with_parent, initargs=(os.getpid(),))
        try:
            return list(pool.map(functools.partial(_checked_job, fn), jobs,
                                 chunksize=max(1, len(jobs) // (8 * workers))))
        except BrokenProcessPool:
            warnings.warn("corpus worker processes failed to start (a script without an "
                          "`if __name__ == '__main__':` guard?); writing in this process instead", stacklevel=3)
        except BaseException:
            _kill_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    return [fn(j) for j in jobs]
