"""The written corpus has the exact HumanML3D and 100STYLE (SMooDi) layouts and reads back through the readers."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from hyperlora_core.data import HumanML3D, Style100
from hyperlora_core.data.corpus import (ACTION_NAMES, CONTENT_CODES, STYLE_NAMES, UNSEEN_STYLES, content_plan,
                                        style_plan, write_corpus)
from hyperlora_core.data.corpus.styles import STYLE_LABELS
from hyperlora_core.motion import features_to_joints
from hyperlora_core.motion.skeleton import BONE_LENGTHS, FEATURE_DIM, MAX_FRAMES, MIN_FRAMES, bone_lengths

SEED = 5
N_CLIPS = 24  # every action at least once
N_STYLE = 2 * len(STYLE_NAMES)  # every style, two content codes


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("corpus")
    return out, write_corpus(out, N_CLIPS, N_STYLE, SEED, mirror_fraction=0.3)


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _ids(path: Path) -> list[str]:
    return path.read_text().split()


def test_every_file_of_both_layouts_is_written(corpus):
    out, summary = corpus
    hml, sty = out / "humanml3d", out / "100style"
    for name in ("Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "all.txt"):
        assert (hml / name).is_file(), name
    for name in ("100STYLE_name_dict_Filter.txt", "100style_smoodi.json", "10content_smoodi.json", "unseen_styles.txt"):
        assert (sty / name).is_file(), name
    assert (out / "corpus.json").is_file()
    ids = _ids(hml / "all.txt")
    assert len(ids) == N_CLIPS + summary.n_mirrored and summary.n_mirrored > 0
    for cid in ids:
        assert re.fullmatch(r"M?\d{6}", cid)
        for sub, ext in (("new_joints", "npy"), ("new_joint_vecs", "npy"), ("texts", "txt")):
            assert (hml / sub / f"{cid}.{ext}").is_file(), (sub, cid)
    assert len(list((sty / "new_joint_vecs").glob("*.npy"))) == N_STYLE


def test_content_clips_have_humanml3d_shapes_and_agree_with_their_features(corpus):
    hml = corpus[0] / "humanml3d"
    for cid in _ids(hml / "all.txt"):
        joints = np.load(hml / "new_joints" / f"{cid}.npy")
        feats = np.load(hml / "new_joint_vecs" / f"{cid}.npy")
        assert joints.dtype == np.float32 and feats.dtype == np.float32
        # HumanML3D's own layout: both files have the same length, the joints recovered from the features.
        assert MIN_FRAMES <= len(feats) <= MAX_FRAMES and joints.shape == (len(feats), 22, 3)
        assert feats.shape[1] == FEATURE_DIM
        np.testing.assert_allclose(features_to_joints(feats), joints, atol=1e-4)
        np.testing.assert_allclose(bone_lengths(joints)[:, 1:], np.broadcast_to(BONE_LENGTHS[1:], (len(joints), 21)),
                                   atol=1e-5)


def test_caption_files_hold_three_humanml3d_lines(corpus):
    hml = corpus[0] / "humanml3d"
    line = re.compile(r"^[a-z0-9 ,.]+#(\S+/[A-Z]+ )*\S+/[A-Z]+#0\.0#0\.0$")
    for cid in _ids(hml / "all.txt"):
        lines = (hml / "texts" / f"{cid}.txt").read_text().splitlines()
        assert len(lines) == 3 and all(line.match(x) for x in lines), lines


def test_splits_partition_the_clips_and_mirrors_follow_their_originals(corpus):
    hml = corpus[0] / "humanml3d"
    splits = {s: _ids(hml / f"{s}.txt") for s in ("train", "val", "test")}
    every = [i for ids in splits.values() for i in ids]
    assert sorted(every) == sorted(_ids(hml / "all.txt")) and len(set(every)) == len(every)
    where = {i: s for s, ids in splits.items() for i in ids}
    for cid, split in where.items():
        if cid.startswith("M"):
            assert where[cid[1:]] == split
    assert len(splits["train"]) > len(splits["test"])


def test_mirrored_copies_swap_sides_in_motion_and_text(corpus):
    hml = corpus[0] / "humanml3d"
    mirrored = [i for i in _ids(hml / "all.txt") if i.startswith("M")]
    for mid in mirrored:
        a, b = np.load(hml / "new_joints" / f"{mid[1:]}.npy"), np.load(hml / "new_joints" / f"{mid}.npy")
        assert a.shape == b.shape
        np.testing.assert_allclose(b[:, 0, 1], a[:, 0, 1], atol=0.02)  # same pelvis height
        original = (hml / "texts" / f"{mid[1:]}.txt").read_text()
        if "left" in original.split("#")[0]:
            assert "right" in (hml / "texts" / f"{mid}.txt").read_text().split("#")[0]


def test_mean_and_std_come_from_the_training_split(corpus):
    hml = corpus[0] / "humanml3d"
    mean, std = np.load(hml / "Mean.npy"), np.load(hml / "Std.npy")
    assert mean.shape == std.shape == (FEATURE_DIM,) and mean.dtype == std.dtype == np.float32
    assert np.all(std > 0) and np.isfinite(mean).all()
    train = np.concatenate([np.load(hml / "new_joint_vecs" / f"{i}.npy") for i in _ids(hml / "train.txt")])
    np.testing.assert_allclose(mean, train.mean(0), atol=1e-4)
    assert len(np.unique(std)) <= 7  # averaged within feature groups, like the released Std.npy


def test_style_set_follows_the_smoodi_layout(corpus):
    sty = corpus[0] / "100style"
    rows = [line.split() for line in (sty / "100STYLE_name_dict_Filter.txt").read_text().splitlines()]
    assert len(rows) == N_STYLE
    by_style = json.loads((sty / "100style_smoodi.json").read_text())
    by_code = json.loads((sty / "10content_smoodi.json").read_text())
    assert set(by_code) == set(CONTENT_CODES)
    for cid, bvh, label in rows:
        style, code, take = re.fullmatch(r"([A-Za-z]+)_([A-Z]+\d?)_(\d\d)\.bvh", bvh).groups()
        assert int(label) == STYLE_LABELS[style] and cid in by_style[style] and cid in by_code[code]
        feats = np.load(sty / "new_joint_vecs" / f"{cid}.npy")
        assert feats.dtype == np.float64 and feats.shape[1] == FEATURE_DIM
        assert len(feats) + 1 >= 200 > MAX_FRAMES  # longer than a model window, like real 100STYLE
        joints = features_to_joints(feats)
        np.testing.assert_allclose(bone_lengths(joints)[:, 1:], np.broadcast_to(BONE_LENGTHS[1:], (len(joints), 21)),
                                   atol=1e-4)
    assert sorted(by_style) == sorted(STYLE_NAMES)
    assert (sty / "unseen_styles.txt").read_text().split() == list(UNSEEN_STYLES)


def test_corpus_json_describes_the_corpus(corpus):
    out, summary = corpus
    meta = json.loads((out / "corpus.json").read_text())
    assert meta["seed"] == SEED and meta["n_clips"] == N_CLIPS and meta["n_style_clips"] == N_STYLE
    assert meta["styles"] == list(STYLE_NAMES) and meta["actions"] == list(ACTION_NAMES)
    assert meta["n_mirrored"] == summary.n_mirrored and meta["version"]
    assert summary.frames > 0 and summary.seconds > 0


def test_the_readers_load_the_corpus_back(corpus):
    out, summary = corpus
    hml = HumanML3D(out / "humanml3d", split="train", strict=True, load_joints=True)
    assert len(hml) == len(_ids(out / "humanml3d" / "train.txt"))
    entries = list(hml)
    assert len(entries) == len(hml) and hml.report.ok
    assert all(len(e.captions) == 3 and e.joints is not None for e in entries)
    mean, std = hml.mean_std()
    assert mean.shape == (FEATURE_DIM,)
    sty = Style100(out / "100style", strict=True)
    assert len(sty) == N_STYLE and sty.scan().ok
    assert sty.labels() == {s: STYLE_LABELS[s] for s in STYLE_NAMES}
    assert sty.unseen_styles() == list(UNSEEN_STYLES)
    for k in range(N_STYLE):
        plan = style_plan(SEED, k)
        info = sty.info(plan["id"])
        assert (info.style, info.content) == (plan["style"], plan["code"])


def test_same_seed_same_bytes_and_clips_do_not_depend_on_the_count(tmp_path, corpus):
    a = _tree(write_corpus(tmp_path / "a", 5, 6, SEED, mirror_fraction=0.3).out_dir and tmp_path / "a")
    b = _tree(write_corpus(tmp_path / "b", 5, 6, SEED, mirror_fraction=0.3, workers=2).out_dir and tmp_path / "b")
    assert a == b  # same arguments -> identical files, in one process or several
    big = _tree(corpus[0])
    shared = [k for k in a if k.startswith(("humanml3d/new_", "humanml3d/texts", "100style/new_"))]
    assert shared and all(a[k] == big[k] for k in shared)  # clip k is clip k in a 5- or a 24-clip corpus
    c = _tree(write_corpus(tmp_path / "c", 5, 6, SEED + 1).out_dir and tmp_path / "c")
    assert c["humanml3d/new_joints/000000.npy"] != a["humanml3d/new_joints/000000.npy"]


def test_plans_cycle_through_actions_and_styles():
    assert [content_plan(0, k)[0] for k in range(len(ACTION_NAMES))] == list(ACTION_NAMES)
    plans = [style_plan(0, k) for k in range(8 * len(STYLE_NAMES))]
    for style in STYLE_NAMES:
        assert sorted(p["code"] for p in plans if p["style"] == style) == sorted(CONTENT_CODES)
    assert len({p["id"] for p in plans}) == len(plans)
    assert all(200 <= p["frames"] <= 400 for p in plans)
