"""The procedural generator makes physically sensible, deterministic, recognisably styled motion."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.data.corpus import ACTION_NAMES, ACTIONS, STYLE_NAMES, UNSEEN_STYLES, WALKING, generate_clip
from hyperlora_core.data.corpus.styles import sample_style, style_mean
from hyperlora_core.motion.metrics import foot_skating_ratio
from hyperlora_core.motion.skeleton import BONE_LENGTHS, JOINT_INDEX, MAX_FRAMES, MIN_FRAMES, bone_lengths

SOME_STYLES = ("Neutral", "Crouched", "Robot", "LimpLeft", "Drunk", "ArmsAboveHead", "Penguin")
REQUIRED_STYLES = (
    "Crouched", "ArmsAboveHead", "LeanLeft", "LeanRight", "BentForward", "Old", "Zombie", "HighKnees", "Stiff",
    "Elated", "LimpLeft", "LimpRight", "WideLegs", "Tiptoe", "Robot", "Drunk", "Akimbo", "ArmsFolded", "Proud",
    "Depressed", "March", "SwimmingArms", "Penguin", "Rushed",
)
REQUIRED_ACTIONS = ("walk_forward", "walk_backward", "sidestep_left", "sidestep_right", "run", "jog_in_place",
                    "jump", "turn_around", "stand_idle", "wave", "kick", "squat", "punch")
J = JOINT_INDEX


def test_the_catalogue_has_every_required_action_and_style():
    assert set(REQUIRED_ACTIONS) <= set(ACTION_NAMES) and len(ACTION_NAMES) >= 12
    assert set(REQUIRED_STYLES) <= set(STYLE_NAMES) and len(STYLE_NAMES) >= 24
    assert set(UNSEEN_STYLES) <= set(STYLE_NAMES)
    assert 0.2 <= len(UNSEEN_STYLES) / len(STYLE_NAMES) <= 0.3


@pytest.mark.parametrize("action", ACTION_NAMES)
def test_every_action_in_several_styles_is_finite_on_the_exact_skeleton(action):
    lo, hi = ACTIONS[action].frames
    assert MIN_FRAMES < lo <= hi <= MAX_FRAMES
    for k, style in enumerate(SOME_STYLES):
        clip = generate_clip(action, style, seed=11 + k)
        assert lo <= len(clip.joints) <= hi
        for joints in (clip.raw, clip.joints):
            assert np.isfinite(joints).all()
            target = np.broadcast_to(BONE_LENGTHS[1:], (len(joints), 21))
            np.testing.assert_allclose(bone_lengths(joints)[:, 1:], target, atol=1e-5)
        # Canonical like HumanML3D: on the floor, frame-0 root over the origin.
        assert abs(clip.joints[..., 1].min()) < 1e-9
        np.testing.assert_allclose(clip.joints[0, 0, [0, 2]], 0.0, atol=1e-9)
        assert len(clip.captions) == 3


def test_walking_feet_stay_planted_in_every_style():
    ratios = [foot_skating_ratio(generate_clip(action, style, seed=3 * i + k).joints)
              for i, style in enumerate(STYLE_NAMES) for k, action in enumerate(WALKING)]
    assert max(ratios) < 0.05
    assert np.mean(ratios) < 0.01


def test_a_planted_toe_does_not_move_and_both_feet_take_turns():
    joints = generate_clip("walk_forward", "Neutral", seed=5, n_frames=160).joints
    for toe in (J["L_foot"], J["R_foot"]):
        low = joints[:, toe, 1] < 1e-6
        assert 0.2 < low.mean() < 0.9  # planted part of the time, swinging the rest
        both = low[1:] & low[:-1]
        step = np.linalg.norm(np.diff(joints[:, toe, :], axis=0), axis=-1)
        assert step[both].max() < 1e-6


def test_same_seed_same_clip_and_different_seeds_vary():
    a = generate_clip("kick", "Zombie", seed=42)
    b = generate_clip("kick", "Zombie", seed=42)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert a.captions == b.captions
    c = generate_clip("kick", "Zombie", seed=43)
    assert a.joints.shape != c.joints.shape or not np.allclose(a.joints, c.joints)


def test_styles_are_distributions_around_their_means():
    rng = np.random.default_rng(0)
    draws = np.array([sample_style("Crouched", rng).leg_ext for _ in range(200)])
    assert draws.std() > 0.005
    assert abs(draws.mean() - style_mean("Crouched").leg_ext) < 0.01
    assert draws.max() < style_mean("Neutral").leg_ext  # the variation never reaches another style


def _root_frame(joints):
    """Joints relative to the pelvis, turned so that the body faces +z (x to the person's left)."""
    across = joints[:, J["L_hip"]] - joints[:, J["R_hip"]]
    yaw = np.arctan2(-across[:, 2], across[:, 0])
    rel = joints - joints[:, :1]
    c, s = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
    x, z = rel[..., 0], rel[..., 2]
    return np.stack([c * x + s * z, rel[..., 1], -s * x + c * z], -1)


def _pair(action, style, seed=7, n_frames=120):
    return (generate_clip(action, "Neutral", seed=seed, n_frames=n_frames).joints,
            generate_clip(action, style, seed=seed, n_frames=n_frames).joints)


def test_crouched_lowers_the_pelvis():
    neutral, crouched = _pair("walk_forward", "Crouched")
    assert crouched[:, 0, 1].mean() < neutral[:, 0, 1].mean() - 0.1


def test_arms_above_head_raises_the_wrists_above_the_head():
    _, up = _pair("walk_forward", "ArmsAboveHead")
    head = up[:, J["head"], 1]
    assert (up[:, J["L_wrist"], 1] > head).mean() > 0.95
    assert (up[:, J["R_wrist"], 1] > head).mean() > 0.95


@pytest.mark.parametrize("style, sign", [("LeanLeft", 1.0), ("LeanRight", -1.0)])
def test_leans_tilt_the_spine_sideways(style, sign):
    neutral, lean = (_root_frame(j) for j in _pair("walk_forward", style))
    side = lean[:, J["neck"], 0].mean() - neutral[:, J["neck"], 0].mean()
    assert sign * side > 0.1


def test_bent_forward_brings_the_neck_ahead_of_the_pelvis():
    neutral, bent = (_root_frame(j) for j in _pair("walk_forward", "BentForward"))
    assert bent[:, J["neck"], 2].mean() > neutral[:, J["neck"], 2].mean() + 0.2


def test_wide_legs_and_tiptoe_change_the_feet():
    neutral, wide = _pair("stand_idle", "WideLegs")
    gap = lambda j: np.abs(j[:, J["L_ankle"], 0] - j[:, J["R_ankle"], 0]).mean()  # noqa: E731
    assert gap(wide) > gap(neutral) + 0.2
    neutral, tiptoe = _pair("stand_idle", "Tiptoe")
    assert tiptoe[:, J["L_ankle"], 1].mean() > neutral[:, J["L_ankle"], 1].mean() + 0.05


def test_robot_moves_in_ticks():
    neutral, robot = _pair("walk_forward", "Robot")
    still = lambda j: (np.linalg.norm(np.diff(j, axis=0), axis=-1).max(1) < 1e-3).mean()  # noqa: E731
    assert still(robot) > 0.15 > still(neutral)


def test_limps_are_asymmetric():
    _, limp = _pair("walk_forward", "LimpLeft", n_frames=160)
    planted = lambda toe: (limp[:, toe, 1] < 1e-6).mean()  # noqa: E731
    assert planted(J["R_foot"]) > planted(J["L_foot"]) + 0.1
