"""The pipeline on s3:// through s3fs against a local S3 server (moto, on 127.0.0.1): shards, cache, plan and
manifest written and read back, a killed run resumed to exactly once, and the one-writer lock (create-if-absent
writes) — the same code paths as a local folder, through fsspec."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.lock import OutputLock
from hyperlora_core.shards import read_output, validate_output

DRIVER = Path(__file__).with_name("fault_driver.py")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    """A moto S3 server with one bucket; yields the environment that points boto at it."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    server = subprocess.Popen([str(Path(sys.executable).parent / "moto_server"), "-H", "127.0.0.1", "-p", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    env = {"AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test", "AWS_DEFAULT_REGION": "us-east-1",
           "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}"}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        import fsspec

        deadline = time.time() + 30
        while True:
            try:
                fsspec.filesystem("s3", skip_instance_cache=True).mkdir("hyperlora-test")
                break
            except Exception:  # noqa: BLE001 - the server is still starting
                if time.time() > deadline:
                    raise
                time.sleep(0.3)
        yield dict(os.environ, OMP_NUM_THREADS="1", RAY_USAGE_STATS_ENABLED="0")
    finally:
        server.terminate()
        server.wait(timeout=10)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _drive(out: str, corpus: Path, stop_at: str, env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(DRIVER), out, str(corpus), stop_at], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _joints(out: str) -> tuple[list[int], bytes]:
    arrays = read_output(out)
    order = np.argsort(arrays.clip_id)
    return [int(arrays.clip_id[i]) for i in order], b"".join(arrays.joints[i].tobytes() for i in order)


def test_a_run_on_s3_is_killed_resumed_and_equals_the_same_run_on_disk(s3, tmp_path, tiny_corpus):
    local = tmp_path / "local"
    done = _drive(str(local), tiny_corpus, "none", s3)
    assert done.wait(timeout=300) == 0, done.stderr.read()[-2000:]
    url = f"s3://hyperlora-test/run-{time.time_ns()}"
    first = _drive(url, tiny_corpus, "shard", s3)
    assert first.stdout.readline().strip() == "AT shard", first.stderr.read()[-2000:]
    os.kill(first.pid, signal.SIGKILL)
    first.wait(timeout=30)
    again = _drive(url, tiny_corpus, "none", s3)
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0 and stdout.strip() == "DONE 3 shards", stderr[-2000:]
    report = validate_output(url)
    assert report.ok and report.rows == 8, report.summary()
    assert _joints(url) == _joints(str(local)), "s3 and a local folder hold the same clips, byte for byte"
    import fsspec

    fs = fsspec.filesystem("s3")
    assert fs.exists(f"{url}/manifest.json") and fs.exists(f"{url}/plan.json") and fs.ls(f"{url}/cache")


def test_the_one_writer_lock_holds_on_s3(s3):
    url = f"s3://hyperlora-test/locked-{time.time_ns()}"
    with OutputLock(url, "augment", log=lambda _: None):
        with pytest.raises(InputError, match="another job is writing this output"):
            OutputLock(url, "transfer", log=lambda _: None).acquire()
    with OutputLock(url, "transfer", log=lambda _: None):
        pass


@pytest.mark.ray
def test_the_ray_job_writes_to_s3_and_a_rerun_has_nothing_to_do(s3, tiny_corpus, quick_fit):
    repo = Path(__file__).resolve().parents[2]
    url = f"s3://hyperlora-test/ray-{time.time_ns()}"
    args = [sys.executable, str(repo / "jobs" / "augment.py"), "--out", url, "--corpus", str(tiny_corpus),
            "--prompts", "2", "--styles", "2", "--variants", "1", "--steps", "3", "--shard-size", "2", *quick_fit]
    env = {k: v for k, v in s3.items() if k != "RAY_ADDRESS"}  # a local Ray: its workers inherit the S3 settings
    done = subprocess.run(args, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    report = validate_output(url)
    assert report.ok and report.rows == 4, report.summary()
    again = subprocess.run(args, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "nothing to do" in again.stdout, again.stdout[-2000:] + again.stderr[-2000:]
