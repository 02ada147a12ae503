"""One writer per output: a live holder refuses a second job, a dead one's lock is taken over, release is clean."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.config import AugmentConfig
from hyperlora_core.pipeline.lock import LOCK_FILE, STALE_AFTER_S, OutputLock, _process_start


def _write_lock(out, **fields):
    doc = {"job": "augment", "host": socket.gethostname(), "pid": 1, "process_start": None,
           "started": "2026-01-01T00:00:00Z", "heartbeat": time.time(), "token": "theirs", **fields}
    out.mkdir(parents=True, exist_ok=True)
    (out / LOCK_FILE).write_text(json.dumps(doc))


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_held_output_refuses_a_second_job_naming_the_holder_until_it_is_released(tmp_path):
    out = tmp_path / "out"
    with OutputLock(str(out), "augment", log=lambda _: None):
        with pytest.raises(InputError, match=r"another job is writing this output.*augment job, pid \d+ on "):
            OutputLock(str(out), "transfer", log=lambda _: None).acquire()
        assert json.loads((out / LOCK_FILE).read_text())["pid"] > 0
    assert not (out / LOCK_FILE).exists()
    with OutputLock(str(out), "transfer", log=lambda _: None):
        assert json.loads((out / LOCK_FILE).read_text())["job"] == "transfer"


def test_the_lock_of_a_dead_process_is_taken_over_saying_why(tmp_path):
    out, lines = tmp_path / "out", []
    pid = _dead_pid()
    _write_lock(out, pid=pid)
    with OutputLock(str(out), "augment", log=lines.append) as lock:
        assert json.loads((out / LOCK_FILE).read_text())["token"] == lock.token
    assert lines == [f"taking over the stale lock {out}/{LOCK_FILE}: pid {pid} on {socket.gethostname()} is not running"]


def test_a_reused_pid_does_not_keep_a_lock_alive(tmp_path):
    out, lines = tmp_path / "out", []
    import os
    _write_lock(out, pid=os.getpid(), process_start="1")  # our pid, but another process's start time
    assert _process_start(os.getpid()) not in (None, "1")
    with OutputLock(str(out), "augment", log=lines.append):
        pass
    assert "is another process now" in lines[0]


def test_a_remote_holder_is_trusted_while_its_heartbeat_is_fresh(tmp_path):
    out = tmp_path / "out"
    _write_lock(out, host="some-other-node", heartbeat=time.time() - 60)
    with pytest.raises(InputError, match="pid 1 on some-other-node.*last heartbeat 60 s ago"):
        OutputLock(str(out), "augment", log=lambda _: None).acquire()
    _write_lock(out, host="some-other-node", heartbeat=time.time() - STALE_AFTER_S - 5)
    lines = []
    with OutputLock(str(out), "augment", log=lines.append):
        pass
    assert "no heartbeat from some-other-node" in lines[0]


def test_the_heartbeat_refreshes_the_file_and_release_keeps_a_lock_that_is_not_ours(tmp_path):
    out = tmp_path / "out"
    lock = OutputLock(str(out), "augment", log=lambda _: None, heartbeat_s=0.05)
    lock.acquire()
    first = json.loads((out / LOCK_FILE).read_text())["heartbeat"]
    time.sleep(0.3)
    assert json.loads((out / LOCK_FILE).read_text())["heartbeat"] > first
    _write_lock(out, token="someone-else")  # taken over while we were away
    lock.release()
    assert json.loads((out / LOCK_FILE).read_text())["token"] == "someone-else"


def test_a_lock_released_with_nothing_written_removes_the_folders_it_made(tmp_path):
    out = tmp_path / "new" / "out"  # a job refused after locking (bad config, other run) leaves no empty output
    with OutputLock(str(out), "augment", log=lambda _: None):
        assert (out / LOCK_FILE).exists()
    assert not (tmp_path / "new").exists()


def test_an_unreadable_lock_is_refused_naming_the_file(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_FILE).write_text("{not json")
    with pytest.raises(InputError, match=rf"{LOCK_FILE}: unreadable job lock"):
        OutputLock(str(out), "augment", log=lambda _: None).acquire()


def test_locks_work_on_an_fsspec_url():
    url = f"memory://lock-test-{time.time_ns()}"
    with OutputLock(url, "augment", log=lambda _: None):
        with pytest.raises(InputError, match="another job is writing"):
            OutputLock(url, "augment", log=lambda _: None).acquire()
    with OutputLock(url, "augment", log=lambda _: None):
        pass


_RACER = """
import sys, time
from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.lock import OutputLock
try:
    with OutputLock(sys.argv[1], "augment", log=lambda _: None):
        print("got", flush=True)
        time.sleep(2)
except InputError:
    print("refused", flush=True)
"""


def test_of_two_processes_racing_for_one_output_exactly_one_wins(tmp_path):
    out = str(tmp_path / "out")
    procs = [subprocess.Popen([sys.executable, "-c", _RACER, out], stdout=subprocess.PIPE, text=True) for _ in range(2)]
    results = sorted(p.communicate(timeout=60)[0].strip() for p in procs)
    assert results == ["got", "refused"]


def test_a_pipeline_job_on_a_locked_output_is_refused_before_any_work(tmp_path):
    from hyperlora_core.pipeline.ray_runner import run

    out = tmp_path / "out"
    with OutputLock(str(out), "augment", log=lambda _: None):
        with pytest.raises(InputError, match="another job is writing this output"):
            run(AugmentConfig(out=str(out), corpus=str(tmp_path / "corpus")), log=lambda _: None)
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE], "nothing planned, nothing written"
