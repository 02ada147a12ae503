"""Style clips on non-locomotion content: the seen styles only, captioned clip by clip, a pure function of
(seed, style, n), written whole or refused."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hyperlora_core.data import Style100
from hyperlora_core.data.corpus import UNSEEN_STYLES, clip_seed, generate_clip
from hyperlora_core.data.corpus.styles import STYLE_LABELS
from hyperlora_core.data.corpus.style_contents import (GESTURE_ACTIONS, MARKER, STYLE_CONTENT_STREAM, clip_plan,
                                                       content_code, seen_styles, write_style_contents)
from hyperlora_core.errors import InputError
from hyperlora_core.motion.features import joints_to_features
from hyperlora_core.motion.recover import features_to_joints

ACTIONS = ("wave", "squat", "jump")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("contents") / "style_contents"
    write_style_contents(out, per_style=3, seed=5, actions=ACTIONS)
    return out


def test_only_seen_styles_are_written_each_on_the_asked_actions_with_their_ids_and_labels(folder):
    ds = Style100(folder)
    assert set(ds.styles()) == set(seen_styles()) and not set(ds.styles()) & set(UNSEEN_STYLES)
    assert len(seen_styles()) == 20 and len(ds) == 20 * 3
    for style in seen_styles():
        label = STYLE_LABELS[style]
        ids = ds.ids_for_style(style)
        assert ids == [f"{(label + 1) * 10000 + 5000 + n:06d}" for n in range(3)]
        assert [ds.info(i).content for i in ids] == ["WAVE", "SQUAT", "JUMP"]
        assert {ds.info(i).label for i in ids} == {label}
    assert ds.info("035001").bvh == "ArmsAboveHead_SQUAT_00.bvh"


def test_every_clip_has_its_own_captions_naming_its_action(folder):
    for clip_id, words in (("015000", ("wave",)), ("015001", ("squat", "crouch", "knees")),
                           ("025002", ("jump", "leap", "hop"))):
        lines = (folder / "texts" / f"{clip_id}.txt").read_text().splitlines()
        assert len(lines) == 3 and all(line.count("#") == 3 for line in lines)
        assert all(any(w in line.split("#")[0] for w in words) for line in lines), lines


def test_a_clip_is_the_generated_style_clip_of_its_own_seed_and_does_not_depend_on_the_others(folder, tmp_path):
    ds = Style100(folder)
    crouched_wave = ds.get(f"{(STYLE_LABELS['Crouched'] + 1) * 10000 + 5000:06d}")
    neutral_wave = ds.get("015000")
    joints = [features_to_joints(c.features) for c in (crouched_wave, neutral_wave)]
    assert joints[0][:, 0, 1].mean() < joints[1][:, 0, 1].mean() - 0.1  # the style is in the clip: a lower pelvis
    label = STYLE_LABELS["Zombie"]  # its own stream (4), index label * 5000 + n: no two styles share draws
    own = generate_clip("squat", "Zombie", clip_seed(5, STYLE_CONTENT_STREAM, label * 5000 + 1))
    np.testing.assert_array_equal(np.load(folder / "new_joint_vecs" / f"{(label + 1) * 10000 + 5001:06d}.npy"),
                                  joints_to_features(own.raw).astype(np.float64))
    fewer = tmp_path / "fewer"
    write_style_contents(fewer, per_style=2, seed=5, actions=ACTIONS)
    for clip_id in ("015000", "015001", "205001"):
        a = np.load(folder / "new_joint_vecs" / f"{clip_id}.npy")
        b = np.load(fewer / "new_joint_vecs" / f"{clip_id}.npy")
        assert a.dtype == np.float64 and np.array_equal(a, b)
    other_seed = tmp_path / "other"
    write_style_contents(other_seed, per_style=2, seed=6, actions=ACTIONS)
    assert not np.array_equal(np.load(other_seed / "new_joint_vecs" / "015000.npy"),
                              np.load(folder / "new_joint_vecs" / "015000.npy"))


def test_clips_cycle_through_the_actions_and_codes_are_the_action_names_upper_cased():
    plan = clip_plan("Crouched", 0, ACTIONS)
    assert plan["action"] == "wave" and plan["code"] == "WAVE" and plan["take"] == 0
    assert clip_plan("Crouched", 4, ACTIONS)["take"] == 1 and clip_plan("Crouched", 4, ACTIONS)["action"] == "squat"
    assert content_code("raise_arms") == "RAISEARMS" and content_code("jumping_jacks") == "JUMPINGJACKS"
    assert len(GESTURE_ACTIONS) == len({content_code(a) for a in GESTURE_ACTIONS})


def test_a_complete_folder_is_reused_and_one_of_other_arguments_or_other_files_refused(folder, tmp_path):
    before = {p.name: p.stat().st_mtime_ns for p in (folder / "new_joint_vecs").iterdir()}
    marker = json.loads((folder / MARKER).read_text())
    assert write_style_contents(folder, per_style=3, seed=5, actions=ACTIONS) == marker
    assert {p.name: p.stat().st_mtime_ns for p in (folder / "new_joint_vecs").iterdir()} == before
    with pytest.raises(InputError, match="holds style contents of other arguments") as err:
        write_style_contents(folder, per_style=4, seed=5, actions=ACTIONS)
    assert str(folder) in str(err.value) and MARKER in str(err.value) and '"per_style": 3' in str(err.value)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=f"not empty and no {MARKER}") as err:
        write_style_contents(busy, per_style=2)
    assert "notes.txt" in str(err.value) and (busy / "notes.txt").read_text() == "mine"
    empty = tmp_path / "empty"
    empty.mkdir()
    write_style_contents(empty, per_style=2, actions=("clap",))
    assert (empty / MARKER).is_file() and not list(tmp_path.glob("empty.tmp-*"))


def test_arguments_are_checked_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match=r"per_style: expected 2 to 5000 .*found 1$"):
        write_style_contents(tmp_path / "a", per_style=1)
    with pytest.raises(ValueError, match=r"per_style: expected 2 to 5000 .*found 5001$"):
        write_style_contents(tmp_path / "a", per_style=5001)
    with pytest.raises(ValueError, match=r"actions: expected names from walk_forward.*found \['moonwalk'\]"):
        write_style_contents(tmp_path / "b", actions=("moonwalk",))
    with pytest.raises(ValueError, match=r"found \[\]"):
        write_style_contents(tmp_path / "c", actions=())
    assert not list(tmp_path.iterdir())
