"""Blended styles: two seen styles' parameter deviations combined within the seen range, never an unseen style,
written whole in the 100STYLE layout, each clip a pure function of (seed, blend, n)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hyperlora_core.data import Style100
from hyperlora_core.data.corpus import UNSEEN_STYLES, clip_seed, generate_clip
from hyperlora_core.data.corpus.actions import CONTENT_CODES
from hyperlora_core.data.corpus.mixtures import (ID_BASE, LABEL_OFFSET, MARKER, MIXTURE_STREAM, Blend, blend_mean,
                                                 plan_blends, write_style_mixtures)
from hyperlora_core.data.corpus.style_contents import seen_styles
from hyperlora_core.data.corpus.styles import STYLE_TABLE, style_mean
from hyperlora_core.errors import InputError
from hyperlora_core.motion.features import joints_to_features
from hyperlora_core.motion.recover import features_to_joints
from hyperlora_core.motion.style_stats import pelvis_height, wrist_above_head


def test_opposite_deviations_add_and_same_way_ones_keep_the_larger_so_no_parameter_leaves_the_seen_range():
    neutral, crouched, bent = style_mean("Neutral"), style_mean("Crouched"), style_mean("BentForward")
    mean = blend_mean(("Crouched", "BentForward"), (1.0, 0.5))
    # spine_pitch: both bend forward (0.35 and 0.5 * 1.0 over neutral): the larger, not their sum
    assert mean.spine_pitch == pytest.approx(neutral.spine_pitch + 0.5 * (bent.spine_pitch - neutral.spine_pitch))
    # leg_ext: both shorten the leg (-0.215 and 0.5 * -0.025): Crouched's
    assert mean.leg_ext == pytest.approx(crouched.leg_ext)
    # speed: both slow (0.7 and 0.75 at half weight, 0.875): the larger deviation, Crouched's
    assert mean.speed == pytest.approx(0.7)
    rushed = blend_mean(("Depressed", "Rushed"), (1.0, 1.0))  # cadence 0.78 and 1.3 point opposite ways: they add
    assert rushed.cadence == pytest.approx(1.0 + (0.78 - 1.0) + (1.3 - 1.0))
    wide = blend_mean(("WideLegs", "Penguin"), (1.0, 1.0))  # toe_out 0.35 and 0.6 both turn out: 0.6, not 0.83
    assert wide.toe_out == pytest.approx(0.6)


def test_the_arm_mode_is_the_one_parent_that_sets_the_arms():
    assert blend_mean(("Crouched", "Zombie"), (0.7, 0.7)).arm_mode == "zombie"
    assert blend_mean(("Aeroplane", "LeanLeft"), (0.7, 0.7)).arm_mode == "aeroplane"
    assert blend_mean(("Crouched", "LeanLeft"), (0.7, 0.7)).arm_mode == "hang"


def test_blends_pair_distinct_seen_styles_with_weights_in_range_and_never_two_arm_styles():
    blends = plan_blends(60, seed=3)
    assert plan_blends(60, seed=3) == blends and plan_blends(60, seed=4) != blends
    assert [b.label for b in blends] == list(range(LABEL_OFFSET, LABEL_OFFSET + 60))
    pairs = [frozenset(b.parents) for b in blends]
    assert len(set(pairs)) == 60 and all(len(p) == 2 for p in pairs)
    for b in blends:
        assert set(b.parents) <= set(seen_styles()) - {"Neutral"}
        assert not set(b.parents) & set(UNSEEN_STYLES)
        assert sum(STYLE_TABLE[p].get("arm_mode", "hang") != "hang" for p in b.parents) <= 1
        assert all(0.6 <= w <= 1.0 for w in b.weights)
        assert b.name == "Mix" + "".join(b.parents) and b.name.isalpha()
    assert plan_blends(5, seed=3) == blends[:5]  # the first k of a longer plan: more blends extend fewer
    with pytest.raises(ValueError, match="n_blends: expected 1 to"):
        plan_blends(0)
    with pytest.raises(ValueError, match="found 1000"):
        plan_blends(1000)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("mix") / "style_mixtures"
    write_style_mixtures(out, n_blends=3, per_style=9, seed=2)
    return out


def test_the_folder_reads_as_100style_with_each_blend_its_own_label_and_contents_cycling(folder):
    ds = Style100(folder)
    blends = plan_blends(3, seed=2)
    assert ds.styles() == [b.name for b in blends] and len(ds) == 27
    for k, b in enumerate(blends):
        ids = ds.ids_for_style(b.name)
        assert ids == [f"{ID_BASE + 100 * k + n:06d}" for n in range(9)]
        assert [ds.info(i).content for i in ids] == [*CONTENT_CODES, CONTENT_CODES[0]]
        assert {ds.info(i).label for i in ids} == {b.label}
        assert all(199 <= ds.get(i).length <= 399 for i in ids)
    marker = json.loads((folder / MARKER).read_text())
    assert marker["blends"] == [b.to_dict() for b in blends] and marker["per_style"] == 9


def test_a_blend_clip_carries_both_parents_styles_in_its_joints():
    blend = Blend("MixCrouchedArmsAboveHead", LABEL_OFFSET, ("Crouched", "ArmsAboveHead"), (0.9, 0.9))
    stats = {}
    for name, mean in (("blend", blend.mean), ("Neutral", None)):
        clips = [generate_clip("walk_forward", name, seed, n_frames=200, style_mean=mean) for seed in range(4)]
        stats[name] = [np.mean([f(c.joints) for c in clips]) for f in (pelvis_height, wrist_above_head)]
    assert stats["blend"][0] < stats["Neutral"][0] - 0.1  # crouched: a lower pelvis
    assert stats["blend"][1] > stats["Neutral"][1] + 0.5  # and the arms above the head


def test_a_clip_is_the_blend_clip_of_its_own_seed(folder):
    blend = plan_blends(3, seed=2)[1]
    plan_id = f"{ID_BASE + 100 + 4:06d}"  # blend 1, clip 4: content code ID (stand_idle)
    ds = Style100(folder)
    clip = ds.get(plan_id)
    own = generate_clip("stand_idle", blend.name, clip_seed(2, MIXTURE_STREAM, 100 + 4), n_frames=clip.length + 1,
                        style_mean=blend.mean)
    np.testing.assert_array_equal(np.load(folder / "new_joint_vecs" / f"{plan_id}.npy"),
                                  joints_to_features(own.raw).astype(np.float64))
    assert features_to_joints(clip.features).shape[1:] == (22, 3)


def test_the_same_arguments_reuse_the_folder_and_others_are_refused_naming_the_marker(folder, tmp_path):
    before = (folder / "100STYLE_name_dict_Filter.txt").stat().st_mtime_ns
    assert write_style_mixtures(folder, n_blends=3, per_style=9, seed=2)["n_blends"] == 3
    assert (folder / "100STYLE_name_dict_Filter.txt").stat().st_mtime_ns == before
    with pytest.raises(InputError, match="holds style mixtures of other arguments") as err:
        write_style_mixtures(folder, n_blends=4, per_style=9, seed=2)
    assert err.value.field == MARKER
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=f"not empty and no {MARKER}"):
        write_style_mixtures(stray, n_blends=1, per_style=2)
    assert (stray / "notes.txt").read_text() == "mine"
    with pytest.raises(ValueError, match="per_style: expected 2 to 100"):
        write_style_mixtures(tmp_path / "one", n_blends=1, per_style=1)
