"""``export_run`` / ``hyperlora export``: a run's shards as a HumanML3D folder the project's own reader
reads back, as per-clip .npz files and as per-clip BVH files; ids and file names map one to one."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bvh import Bvh

from hyperlora_core.data import HumanML3D
from hyperlora_core.errors import InputError
from hyperlora_core.motion import JOINT_NAMES, bvh
from hyperlora_core.pipeline.config import AugmentConfig
from hyperlora_core.pipeline.export import export_run, split_of
from hyperlora_core.pipeline.job import prepare
from hyperlora_core.pipeline.precompute import UNCOND_KEY_TEXTS, style_task, text_chunks, text_task
from hyperlora_core.shards.read import read_output
from hyperlora_core.pipeline.worker import ShardWorker, WorkerSettings

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
HYPERLORA = str(Path(sys.executable).parent / "hyperlora")


def _run_output(out: Path, corpus: Path, write_features: bool = True) -> str:
    """A real two-shard augment output written without Ray (prepare -> precompute -> ShardWorker)."""
    cfg = AugmentConfig(out=str(out), corpus=str(corpus), prompts=2, styles=2, variants=1, steps=2,
                        batch_size=4, shard_size=3, include_unstylized=True, write_features=write_features,
                        scorers="none")
    job = prepare(cfg, log=lambda _: None)
    sampler = cfg.sampler_config()
    chunks = [t for _, t in text_chunks(job.plan.texts(), 256)] + [list(UNCOND_KEY_TEXTS)]
    text_task(cfg.weights, job.model_hash, chunks, job.cache)
    style_task(cfg.weights, job.model_hash, [(s.id, s.features) for s in job.styles], sampler, job.cache)
    settings = WorkerSettings(out=cfg.out, cache=job.cache, weights=cfg.weights, sampler=sampler,
                              batch_size=cfg.batch_size, write_features=write_features, text_chunk=256,
                              scorers=cfg.scorers)
    for shard in range(job.plan.n_shards):
        ShardWorker(job.plan, settings).run_shard(shard)
    return cfg.out


@pytest.fixture(scope="module")
def run(tmp_path_factory, tiny_corpus) -> str:
    return _run_output(tmp_path_factory.mktemp("export") / "out", tiny_corpus)


def test_the_humanml3d_export_reads_back_clip_for_clip(run, tmp_path):
    arrays = read_output(run)
    report = export_run(run, tmp_path / "hml", "humanml3d")
    assert report.clips == len(arrays) == 6 and sum(report.splits.values()) == 6
    data = HumanML3D(tmp_path / "hml", split="all", strict=True)
    entries = {e.name: e for e in data}
    with open(tmp_path / "hml" / "mapping.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["clip_id"]) for r in rows] == arrays.clip_id.tolist()
    assert len({r["file"] for r in rows}) == 6 and set(entries) == {r["file"] for r in rows}
    for i, r in enumerate(rows):
        e = entries[r["file"]]
        assert np.array_equal(e.features, arrays.features[i])
        assert np.array_equal(np.load(tmp_path / "hml" / "new_joints" / f"{r['file']}.npy"), arrays.joints[i])
        assert e.captions[0].text == arrays.prompts[i] and e.captions[0].tokens[0].endswith("/OTHER")
        assert r["split"] == split_of(arrays.clip_id[i]) and r["style_label"] == (arrays.style_labels[i] or "")
    styles = dict(line.split(" ", 1) for line in (tmp_path / "hml" / "styles.txt").read_text().splitlines())
    assert sorted(styles.values()).count("-") == arrays.style_labels.count(None) == 2  # the unstylized rows
    mean, std = data.mean_std()
    assert mean.shape == std.shape == (263,) and (std > 0).all()
    for split, n in report.splits.items():
        assert len(HumanML3D(tmp_path / "hml", split=split)) == n


def test_split_of_is_stable_and_roughly_humanml3d_s_proportions():
    assert split_of(3919956152226172375) == split_of(3919956152226172375)
    counts = {s: 0 for s in ("train", "val", "test")}
    for i in range(4000):
        counts[split_of(i)] += 1
    assert 0.77 < counts["train"] / 4000 < 0.83 and 0.03 < counts["val"] / 4000 < 0.07


def test_npz_export_holds_joints_features_and_metadata(run, tmp_path):
    arrays = read_output(run)
    export_run(run, tmp_path / "npz", "npz")
    with open(tmp_path / "npz" / "mapping.csv") as f:
        rows = list(csv.DictReader(f))
    for i, r in enumerate(rows):
        z = np.load(tmp_path / "npz" / f"{r['file']}.npz")
        meta = json.loads(str(z["meta"]))
        assert meta["clip_id"] == int(arrays.clip_id[i]) and meta["prompt"] == arrays.prompts[i]
        assert np.array_equal(z["joints"], arrays.joints[i]) and np.array_equal(z["features"], arrays.features[i])
        assert set(meta["metrics"]) == set(arrays.metrics)


def _bvh_positions(text: str) -> np.ndarray:
    """(T, 22, 3) joints of a BVH file in JOINT_NAMES order: channels composed left to right, degrees
    (tests/motion/test_bvh.py checks the same reading on rigid clips)."""
    doc = Bvh(text)
    frames = np.array(doc.frames, dtype=np.float64)
    glob, pos, col = {}, {}, 0
    for name in doc.get_joints_names():
        rot, move = np.eye(3), np.zeros((len(frames), 3))
        for ch in doc.joint_channels(name):
            a = np.deg2rad(frames[:, col])
            if ch.endswith("rotation"):
                i, j = [(1, 2), (2, 0), (0, 1)]["XYZ".index(ch[0])]
                m = np.broadcast_to(np.eye(3), (len(frames), 3, 3)).copy()
                m[:, i, i], m[:, i, j], m[:, j, i], m[:, j, j] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
                rot = rot @ m
            else:
                move[:, "XYZ".index(ch[0])] = frames[:, col]
            col += 1
        parent = doc.joint_parent(name)
        offset = np.array(doc.joint_offset(name))
        base = (0.0, np.eye(3)) if parent is None else (pos[parent.name], glob[parent.name])
        pos[name] = base[0] + base[1] @ offset + move
        glob[name] = base[1] @ rot
    return np.stack([pos[n] for n in JOINT_NAMES], axis=1)


def test_bvh_export_writes_one_file_per_clip_that_replays_its_joints(run, tmp_path):
    """Each file replays the skeleton solved from its clip (to 1e-5 m), and the report names how far that
    is from the clip's joints. Rigid clips come back to 2.3e-6 m (tests/motion/test_bvh.py); the embedded
    model's clips change bone lengths within a clip (shins by up to 18 cm), which a BVH cannot hold:
    measured max 10.2 cm (ankles), mean 9 mm on these clips."""
    arrays = read_output(run)
    report = export_run(run, tmp_path / "bvh", "bvh")
    with open(tmp_path / "bvh" / "mapping.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["clip_id"]) for r in rows] == arrays.clip_id.tolist() and report.clips == 6
    files = sorted(p.name for p in (tmp_path / "bvh").iterdir())
    assert files == sorted([f"{r['file']}.bvh" for r in rows] + ["mapping.csv"])
    worst = 0.0
    for i, r in enumerate(rows):
        text = (tmp_path / "bvh" / f"{r['file']}.bvh").read_text()
        doc = Bvh(text)
        assert doc.nframes == len(arrays.joints[i]) == int(r["frames"]) and doc.frame_time == pytest.approx(0.05)
        replayed = _bvh_positions(text)
        np.testing.assert_allclose(replayed, bvh.solve(arrays.joints[i]).positions(), atol=1e-5)
        worst = max(worst, float(np.linalg.norm(replayed - arrays.joints[i], axis=-1).max()))
    assert report.bvh_max_error == pytest.approx(worst, abs=1e-5)
    assert f"BVH joint error up to {report.bvh_max_error * 1000:.2f} mm" in report.summary()
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    done = subprocess.run([HYPERLORA, "export", run, str(tmp_path / "cli"), "--format", "bvh"], capture_output=True,
                          text=True, env=env, timeout=120)
    assert done.returncode == 0 and "6 clips as bvh" in done.stdout, done.stderr
    assert len(list((tmp_path / "cli").glob("*.bvh"))) == 6


def test_a_run_without_stored_features_exports_features_from_its_joints(tmp_path, tiny_corpus):
    out = _run_output(tmp_path / "nofeat", tiny_corpus, write_features=False)
    report = export_run(out, tmp_path / "hml", "humanml3d")
    assert report.recomputed_features == report.clips == 6
    entry = next(iter(HumanML3D(tmp_path / "hml", split="all")))
    assert entry.features.shape[1] == 263 and np.isfinite(entry.features).all()


def test_bad_requests_are_refused_naming_what_is_wrong(run, tmp_path):
    with pytest.raises(InputError, match="--format"):
        export_run(run, tmp_path / "x", "bvh2")
    with pytest.raises(InputError, match="no clips"):
        export_run(str(tmp_path / "empty"), tmp_path / "y")
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    done = subprocess.run([HYPERLORA, "export", run, str(tmp_path / "cli"), "--format", "npz"], capture_output=True,
                          text=True, env=env, timeout=120)
    assert done.returncode == 0 and "6 clips as npz" in done.stdout, done.stderr
