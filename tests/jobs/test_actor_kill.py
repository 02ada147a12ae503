"""A sampler actor SIGKILLed in the middle of a job loses nothing: after the job ends (Ray Data may replace
the actor and finish, or fail the job), a rerun leaves every planned clip exactly once and keeps the shards
already written (same bytes, same modification time)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hyperlora_core.shards.check import validate_output
from hyperlora_core.shards.read import read_output
from hyperlora_core.shards.write import finished_shards, shard_url

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.ray, pytest.mark.slow]

_ACTOR_PIDS = ("import ray, sys; from ray.util.state import list_actors; ray.init(address=sys.argv[1], "
               "log_to_driver=False); print(' '.join(str(a.pid) for a in list_actors(filters=[('state', '=', "
               "'ALIVE')]) if 'MapWorker' in a.class_name or 'ShardActor' in a.class_name))")


def test_a_killed_sampler_actor_resumes_to_exactly_once(tmp_path, tiny_corpus, ray_cluster, quick_fit):
    start_head, _ = ray_cluster
    head = start_head(tmp_path, num_cpus=2)
    out = tmp_path / "out"
    args = [sys.executable, str(REPO / "jobs" / "augment.py"), "--ray-address", head.address, "--out", str(out),
            "--corpus", str(tiny_corpus), "--prompts", "4", "--styles", "3", "--variants", "2", "--steps", "20",
            "--shard-size", "1", "--batch-size", "1", *quick_fit]
    try:
        job = subprocess.Popen(args, cwd=REPO, env=head.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.time() + 300
        while time.time() < deadline and not finished_shards(str(out)):
            time.sleep(0.5)
        assert finished_shards(str(out)), "no shard was written in time"
        pids = subprocess.run([sys.executable, "-c", _ACTOR_PIDS, head.address], env=head.env, capture_output=True,
                              text=True, timeout=120).stdout.split()
        assert pids, "no live sampler actor found"
        os.kill(int(pids[0]), signal.SIGKILL)
        killed_at = finished_shards(str(out))
        assert len(killed_at) < 24, "the job finished before an actor could be killed; make it longer"
        first_log, _ = job.communicate(timeout=600)
        before = {i: (Path(shard_url(str(out), i)).stat().st_mtime_ns, Path(shard_url(str(out), i)).read_bytes())
                  for i in finished_shards(str(out))}
        again = subprocess.run(args, cwd=REPO, env=head.env, capture_output=True, text=True, timeout=600)
        assert again.returncode == 0, first_log[-3000:] + again.stdout[-3000:] + again.stderr[-3000:]
    finally:
        head.stop()
    assert {i: (Path(shard_url(str(out), i)).stat().st_mtime_ns, Path(shard_url(str(out), i)).read_bytes())
            for i in before} == before, "shards written before the rerun were not redone"
    report = validate_output(str(out))
    assert report.ok and report.rows == 24, report.summary()
    assert len(set(read_output(str(out)).clip_id.tolist())) == 24
