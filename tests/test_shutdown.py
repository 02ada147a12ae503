"""Entry points end through ``run_then_exit``: the status is the command's, Python-level cleanup runs,
output is flushed, and native teardown (pyarrow's thread pools, apache/arrow#34314) is skipped."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from hyperlora_core.shutdown import exit_code


def _script(body: str, tmp_path, *args: str) -> subprocess.CompletedProcess:
    code = textwrap.dedent(f"""
        import atexit, sys
        from hyperlora_core.shutdown import run_then_exit
        atexit.register(lambda: open({str(tmp_path / 'cleaned')!r}, 'w').write('yes'))
        sys.stdout.write('unflushed output')  # no newline: only an explicit flush gets it out
    """) + textwrap.dedent(body)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # a pipe is then block-buffered
    env.pop("HYPERLORA_DEBUG", None)
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=60, env=env)


@pytest.mark.parametrize(("body", "status"), [
    ("run_then_exit(lambda: 3)", 3),
    ("run_then_exit(lambda: None)", 0),
    ("def main():\n    raise SystemExit(2)\nrun_then_exit(main)", 2),
])
def test_the_status_is_the_commands_and_cleanup_and_output_survive(body, status, tmp_path):
    done = _script(body, tmp_path)
    assert done.returncode == status, done.stderr
    assert done.stdout == "unflushed output"
    assert (tmp_path / "cleaned").read_text() == "yes"


def test_an_uncaught_exception_is_one_line_and_status_1_and_debug_shows_its_traceback(tmp_path):
    body = "def main():\n    raise RuntimeError('boom in main')\nrun_then_exit(main)"
    done = _script(body, tmp_path)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: internal error: RuntimeError: boom in main (a bug: rerun with --debug for the traceback and report it)"]
    assert (tmp_path / "cleaned").read_text() == "yes"
    debug = _script(body + "", tmp_path, "--debug")
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "RuntimeError: boom in main" in debug.stderr


def test_the_debug_flag_is_taken_out_of_argv_before_the_command_parses_it(tmp_path):
    done = _script("run_then_exit(lambda: len(sys.argv))", tmp_path, "--debug", "x")
    assert done.returncode == 2, "sys.argv = [prog, 'x']"


def test_ctrl_c_says_what_was_kept_and_gives_status_130(tmp_path):
    done = _script("def main():\n    raise KeyboardInterrupt\nrun_then_exit(main)", tmp_path)
    assert done.returncode == 130 and "Traceback" not in done.stderr
    assert "interrupted: the shards written so far are kept" in done.stderr
    assert (tmp_path / "cleaned").read_text() == "yes"


def test_a_message_exit_prints_it_and_gives_status_1(tmp_path):
    done = _script("def main():\n    raise SystemExit('error: bad config.yaml')\nrun_then_exit(main)", tmp_path)
    assert done.returncode == 1 and "error: bad config.yaml" in done.stderr


def test_exit_code_follows_sys_exit():
    assert exit_code(None) == 0 and exit_code(0) == 0 and exit_code(4) == 4 and exit_code(True) == 1
    assert exit_code(256 + 3) == 3  # the kernel keeps the low byte
