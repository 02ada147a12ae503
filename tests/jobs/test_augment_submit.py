"""The real path CI must prove: a private Ray head (2 CPUs), ``ray job submit`` of jobs/augment.py and
jobs/transfer.py on the embedded default, shards checked; a job stopped mid-run resumes to exactly-once."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from hyperlora_core.shards.check import validate_output
from hyperlora_core.shards.read import read_output
from hyperlora_core.shards.write import finished_shards, shard_url
from schemas.clip_shard import CLIP_SHARD_SCHEMA

REPO = Path(__file__).resolve().parents[2]
RAY = str(Path(sys.executable).parent / "ray")


pytestmark = [pytest.mark.ray, pytest.mark.slow]


@pytest.fixture(scope="module")
def head(ray_head):
    return ray_head


def _submit(head, *args: str, wait: bool = True, timeout: int = 420) -> subprocess.CompletedProcess:
    cmd = [RAY, "job", "submit", "--address", head.dashboard, "--working-dir", str(REPO)]
    if not wait:
        cmd.append("--no-wait")
    cmd += ["--", "python", *args]
    return subprocess.run(cmd, cwd=REPO, env=head.env, capture_output=True, text=True, timeout=timeout)


def test_ray_job_submit_augment_writes_every_planned_clip(head, tmp_path, tiny_corpus, quick_fit):
    out = tmp_path / "aug"
    done = _submit(head, "jobs/augment.py", "--out", str(out), "--prompts", "2", "--styles", "3", "--variants", "2",
                   "--steps", "4", "--shard-size", "5", "--corpus", str(tiny_corpus), *quick_fit)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
    assert "succeeded" in done.stdout and "done: 12 clips written" in done.stdout
    report = validate_output(str(out))
    assert report.ok, report.summary()
    arrays = read_output(str(out))
    assert len(arrays.clip_id) == 2 * 3 * 2 == report.rows and report.error_rows == 0
    assert all(np.isfinite(j).all() and j.shape[1:] == (22, 3) for j in arrays.joints)
    for name in ("foot_skating_ratio", "style_similarity", "ground_penetration", "mean_jerk"):
        assert np.isfinite(arrays.metrics[name]).all(), name
    for name in ("style_pred_prob", "style_ref_prob", "text_match_distance"):  # the shipped judges ran
        assert np.isfinite(arrays.scores[name]).all(), name
    table = pq.read_table(next((out / "shards").glob("*.parquet")))
    assert table.schema.remove_metadata().equals(CLIP_SHARD_SCHEMA.remove_metadata())
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["counts"]["planned"] == manifest["counts"]["written"] == 12
    assert manifest["model_hash"] and manifest["clips_per_s"] > 0 and manifest["cluster"]["cpus"] == 2
    assert arrays.scorer_hash == [manifest["scorer_hash"]] * 12
    code = ("import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False); "
            "ds = ray.data.read_parquet(sys.argv[2]); print('rows', ds.count(), ds.schema().names[:3])")
    reader = subprocess.run([sys.executable, "-c", code, head.address, str(out / "shards")], env=head.env,
                            capture_output=True, text=True, timeout=300)
    assert "rows 12" in reader.stdout, reader.stderr[-3000:]


def test_two_separate_submits_with_one_and_two_actors_write_byte_identical_shards(head, tmp_path, tiny_corpus,
                                                                                   quick_fit):
    """A clip depends on its seed and the models only: two ``ray job submit`` runs of one config, one with a
    single sampler actor and one with two, write the same shard files byte for byte."""
    runs = {}
    for actors in ("1", "2"):
        out = tmp_path / f"actors{actors}"
        done = _submit(head, "jobs/augment.py", "--out", str(out), "--prompts", "2", "--styles", "2", "--variants",
                       "2", "--steps", "3", "--shard-size", "3", "--actors", actors, "--corpus", str(tiny_corpus),
                       *quick_fit)
        assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
        assert f"{actors} actor(s) on cpu" in done.stdout, done.stdout[-3000:]
        runs[actors] = sorted((out / "shards").glob("shard-*.parquet"))
    one, two = runs["1"], runs["2"]
    assert [f.name for f in one] == [f.name for f in two] and len(one) == 3  # 8 clips in shards of 3
    for a, b in zip(one, two, strict=True):
        assert a.read_bytes() == b.read_bytes(), f"{a.name} differs between 1 and 2 actors"


def test_a_stopped_job_resumes_and_writes_each_clip_exactly_once(head, tmp_path, tiny_corpus, quick_fit):
    out = tmp_path / "resume"
    # 24 one-clip shards of 20 steps: long enough (tens of seconds even on an idle machine) to stop mid-run.
    args = ("jobs/augment.py", "--out", str(out), "--prompts", "4", "--styles", "3", "--variants", "2", "--steps", "20",
            "--shard-size", "1", "--batch-size", "1", "--corpus", str(tiny_corpus), *quick_fit)
    started = _submit(head, *args, wait=False)
    assert started.returncode == 0, started.stderr
    job_id = next(line.split("'")[1] for line in started.stdout.splitlines() if "submitted successfully" in line)
    deadline = time.time() + 300
    while time.time() < deadline and not finished_shards(str(out)):
        time.sleep(0.5)
    assert finished_shards(str(out)), "no shard was written in time"
    subprocess.run([RAY, "job", "stop", "--address", head.dashboard, job_id], env=head.env, capture_output=True,
                   timeout=120)
    time.sleep(2)  # a shard in flight when the stop arrived lands now or never
    partial = finished_shards(str(out))
    assert len(partial) < 24, "the job finished before it could be stopped; make it longer"

    def written(i: int) -> tuple[int, bytes]:
        path = Path(shard_url(str(out), i))
        return path.stat().st_mtime_ns, path.read_bytes()

    before = {i: written(i) for i in partial}
    again = _submit(head, *args)
    assert again.returncode == 0, again.stdout[-4000:]
    assert "already written" in again.stdout
    # the finished shards were neither sampled nor written again: same bytes, same modification time
    assert {i: written(i) for i in partial} == before
    report = validate_output(str(out))
    assert report.ok and report.rows == 24, report.summary()
    arrays = read_output(str(out))
    assert len(set(arrays.clip_id.tolist())) == 24
    third = _submit(head, *args)
    assert third.returncode == 0 and "nothing to do" in third.stdout
