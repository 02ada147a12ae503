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

    An uncaught exception becomes one line on stderr (:func:`hyperlora_core.failures.describe`: what went
    wrong, where, and what to do) and status 1 or 2; with ``--debug`` (removed from ``sys.argv`` before
    ``main`` runs) or ``HYPERLORA_DEBUG=1`` its traceback is printed too. Ctrl-C says what was kept
    and leaves with status 130, as the shell expects of SIGINT.
    """
    from .failures import DEBUG_FLAG, INTERRUPTED, debug_requested, describe

    debug = debug_requested(sys.argv[1:])
    sys.argv[1:] = [a for a in sys.argv[1:] if a != DEBUG_FLAG]
    try:
        code = exit_code(main())
    except SystemExit as done:
        code = exit_code(done.code)
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print(INTERRUPTED, file=sys.stderr)
        code = 130
    except BaseException as exc:  # noqa: BLE001 - every failure ends as one clear line and a status
        if debug:
            traceback.print_exc()
        line, code = describe(exc)
        print(line, file=sys.stderr)
    exit_process(code)
