"""Ending a command's process without native teardown.

pyarrow's C++ thread pools can call ``std::terminate`` while the interpreter finalises ("terminate called
without an active exception", apache/arrow#34314), turning a command that has printed and written
everything into a SIGABRT. Measured here: 6 of 40 ``hyperlora inspect`` runs on one small output
exited 134. Every entry point therefore ends through :func:`run_then_exit`: Python-level cleanup
(``atexit`` handlers such as Ray's shutdown and logging's flush, then the standard streams) runs as
usual, and only the C++ static destructors are skipped.
"""
from __future__ import annotations

import atexit
import os
import sys
import traceback
from typing import Callable, NoReturn


def exit_code(value: object) -> int:
    """The process exit status ``sys.exit(value)`` would give: None → 0, an int as is, anything else
    is printed to stderr and gives 1."""
    if value is None:
        return 0
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value & 0xFF
    print(value, file=sys.stderr)
    return 1


def exit_process(code: int) -> NoReturn:
    """Run the ``atexit`` handlers, flush stdout/stderr and leave with ``code``."""
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe must not change the exit status
            pass
    os._exit(code)


def run_then_exit(main: Callable[[], object]) -> NoReturn:
    """Call ``main`` and end the process with its result (a return value or a ``SystemExit``).

    An uncaught exception prints its traceback and gives status 1, as the interpreter would;
    KeyboardInterrupt keeps Python's own handling (status 130 and the signal's semantics).
    """
    try:
        code = exit_code(main())
    except SystemExit as done:
        code = exit_code(done.code)
    except KeyboardInterrupt:
        raise
    except BaseException:  # noqa: BLE001 - reported exactly as the interpreter would, then status 1
        traceback.print_exc()
        code = 1
    exit_process(code)
