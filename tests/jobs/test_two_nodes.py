"""Two Ray nodes write the same bytes as one: a head and a worker joined on this machine, then the same job
on a one-node local Ray; every shard must match byte for byte (docs/reliability.md)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hyperlora_core.shards.check import validate_output
from hyperlora_core.shards.write import list_shards

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.ray, pytest.mark.slow]


def _augment(out: Path, corpus: Path, env: dict, *extra: str) -> subprocess.CompletedProcess:
    args = [sys.executable, str(REPO / "jobs" / "augment.py"), "--out", str(out), "--corpus", str(corpus),
            "--prompts", "2", "--styles", "2", "--variants", "2", "--steps", "3", "--shard-size", "2",
            "--sampler.reference_fit_steps", "4", *extra]  # the conftest's quick_fit: this tests the cluster
    return subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)


def test_a_two_node_cluster_writes_the_shards_a_single_node_writes(tmp_path, tiny_corpus, ray_cluster):
    start_head, add_worker_node = ray_cluster
    head = start_head(tmp_path, num_cpus=1)
    try:
        add_worker_node(head, num_cpus=2)
        code = ("import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False); "
                "print(sum(1 for n in ray.nodes() if n['Alive']), int(ray.cluster_resources()['CPU']))")
        probe = subprocess.run([sys.executable, "-c", code, head.address], env=head.env, capture_output=True,
                               text=True, timeout=120)
        assert probe.stdout.split() == ["2", "3"], probe.stderr[-2000:]
        two = _augment(tmp_path / "two", tiny_corpus, head.env, "--ray-address", head.address, "--actors", "2")
        assert two.returncode == 0, two.stdout[-3000:] + two.stderr[-3000:]
        assert "cluster: 3 CPUs, 0 GPUs; 2 actor(s) on cpu" in two.stdout
    finally:
        head.stop()
    env = {k: v for k, v in head.env.items() if k != "RAY_ADDRESS"}
    one = _augment(tmp_path / "one", tiny_corpus, env)
    assert one.returncode == 0, one.stdout[-3000:] + one.stderr[-3000:]
    for out in ("two", "one"):
        report = validate_output(str(tmp_path / out))
        assert report.ok and report.rows == 8, report.summary()
    two_files, one_files = list_shards(str(tmp_path / "two")), list_shards(str(tmp_path / "one"))
    assert [os.path.basename(f) for f in two_files] == [os.path.basename(f) for f in one_files]
    assert len(two_files) == 4
    for a, b in zip(two_files, one_files):
        assert Path(a).read_bytes() == Path(b).read_bytes(), f"{os.path.basename(a)} differs between 2 nodes and 1"
