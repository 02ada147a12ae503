"""Faults lose nothing: a driver killed at any point, transient write errors and a full disk all end, after a
rerun, with every planned clip exactly once, the same bytes as an uninterrupted run, and validate ok."""
from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import fsspec
import numpy as np
import pytest
from fsspec.implementations.memory import MemoryFileSystem

from hyperlora_core.errors import InputError
from hyperlora_core.failures import describe
from hyperlora_core.pipeline.config import AugmentConfig
from hyperlora_core.pipeline.job import prepare
from hyperlora_core.pipeline.local import local_worker
from hyperlora_core.shards import list_shards, read_output, validate_output

DRIVER = Path(__file__).with_name("fault_driver.py")
PLANNED = 8  # 2 prompts × 2 styles × 2 variants, in 4 shards of 2


def _joints(out: str) -> tuple[list[int], bytes]:
    arrays = read_output(out)
    order = np.argsort(arrays.clip_id)
    return [int(arrays.clip_id[i]) for i in order], b"".join(arrays.joints[i].tobytes() for i in order)


def _drive(out: Path, corpus: Path, stop_at: str) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", RAY_USAGE_STATS_ENABLED="0")
    return subprocess.Popen([sys.executable, str(DRIVER), str(out), str(corpus), stop_at], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory, tiny_corpus):
    out = tmp_path_factory.mktemp("clean") / "out"
    done = _drive(out, tiny_corpus, "none")
    stdout, stderr = done.communicate(timeout=300)
    assert done.returncode == 0 and "DONE 4 shards" in stdout, stderr[-2000:]
    return _joints(str(out))


@pytest.mark.slow
@pytest.mark.parametrize("point", ["plan", "shard", "manifest"])
def test_a_driver_killed_at_any_point_resumes_to_exactly_once(point, tmp_path, tiny_corpus, clean_run):
    out = tmp_path / "out"
    proc = _drive(out, tiny_corpus, point)
    line = proc.stdout.readline()
    assert line.strip() == f"AT {point}", proc.stderr.read()[-2000:]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (out / "manifest.json").exists()
    again = _drive(out, tiny_corpus, "none")
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr[-2000:]
    assert stdout.strip() == f"DONE {({'plan': 4, 'shard': 3, 'manifest': 0})[point]} shards"
    report = validate_output(str(out))
    assert report.ok and report.rows == PLANNED, report.summary()
    assert _joints(str(out)) == clean_run, "same clips, same bytes as the run that was never killed"


class FlakyFS(MemoryFileSystem):
    """An fsspec store whose next ``fail`` writes under ``shards/`` raise ``OSError(code)`` (the real
    filesystem can be made to fail on demand only this way here)."""

    protocol = "flaky"
    fail = 0
    code = errno.EIO

    def _open(self, path, mode="rb", **kw):
        if "w" in mode and "/shards/" in path and FlakyFS.fail > 0:
            FlakyFS.fail -= 1
            raise OSError(FlakyFS.code, os.strerror(FlakyFS.code), path)
        return super()._open(path, mode, **kw)


fsspec.register_implementation("flaky", FlakyFS, clobber=True)


def _run_in_process(out: str, corpus: Path) -> tuple[list[int], list[BaseException]]:
    """One job's shards in this process; the shards that failed and why."""
    cfg = AugmentConfig(out=out, corpus=str(corpus), prompts=2, styles=2, variants=2, steps=3, batch_size=4,
                        shard_size=2)
    job = prepare(cfg, log=lambda _: None)
    worker = local_worker(job)
    failed, errors = [], []
    for k in job.pending:
        try:
            worker.run_shard(k)
        except InputError as err:
            failed.append(k)
            errors.append(err)
    return failed, errors


@pytest.mark.parametrize("code", [errno.EIO, errno.ENOSPC])
def test_failed_shard_writes_leave_nothing_half_written_and_a_rerun_completes(code, tiny_corpus, clean_run):
    out = f"flaky://faults-{uuid.uuid4().hex}"
    FlakyFS.fail, FlakyFS.code = 2, code
    failed, errors = _run_in_process(out, tiny_corpus)
    assert len(failed) == 2 and FlakyFS.fail == 0
    assert len(list_shards(out)) == 2, "the failed shards left no file under a shard's name"
    assert not [p for p in FlakyFS().find(out.split("://")[1]) if ".tmp-" in p], "no temporary file is left"
    line, status = describe(errors[0])
    assert "cannot write" in line and os.strerror(code) in line, line
    if code == errno.ENOSPC:
        assert "the disk is full" in line and status == 1, "a fault of the machine, with what to do"
    else:
        assert status == 2, "the location refused the write: named like any bad --out"
    again, _ = _run_in_process(out, tiny_corpus)
    assert again == []
    report = validate_output(out)
    assert report.ok and report.rows == PLANNED, report.summary()
    assert _joints(out) == clean_run
