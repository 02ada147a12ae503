"""Physical style statistics: each reads the posture or rhythm it names, in the body's own frame."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.motion.skeleton import JOINT_INDEX as J
from hyperlora_core.motion.style_stats import STATISTICS, STYLE_STATISTIC, cadence, style_statistics


def rotate_y(joints: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return joints @ rot.T


def test_statistics_do_not_depend_on_heading_or_place(synthetic_joints):
    j = synthetic_joints(3, frames=80)
    moved = rotate_y(j, 1.1) + np.array([2.0, 0.0, -3.0])
    a, b = style_statistics(j), style_statistics(moved)
    for k in STATISTICS:
        assert a[k] == pytest.approx(b[k], abs=1e-6), k


def test_lowering_the_body_lowers_the_pelvis_height_only_by_that_much(synthetic_joints):
    j = synthetic_joints(1)
    low = j.copy()
    low[..., 1] -= 0.15
    assert style_statistics(low)["pelvis_height"] == pytest.approx(style_statistics(j)["pelvis_height"] - 0.15)
    assert style_statistics(low)["wrist_above_head"] == pytest.approx(style_statistics(j)["wrist_above_head"])


def test_raised_wrists_and_forward_arms_and_lean_are_read_in_the_body_frame(synthetic_joints):
    j = synthetic_joints(2)
    base = style_statistics(j)
    up = j.copy()
    up[:, J["L_wrist"], 1] = up[:, J["head"], 1] + 0.3
    assert style_statistics(up)["wrist_above_head"] == pytest.approx(0.3)
    across = j[:, J["L_hip"]] - j[:, J["R_hip"]]
    across[:, 1] = 0
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    fwd = np.cross(across, [0.0, 1.0, 0.0])
    ahead = j.copy()
    for w in ("L_wrist", "R_wrist"):
        ahead[:, J[w]] += 0.4 * fwd
    assert style_statistics(ahead)["arms_forward"] == pytest.approx(base["arms_forward"] + 0.4, abs=1e-6)
    lean = j.copy()
    lean[:, J["neck"]] += 0.2 * across  # neck towards the left hip: a lean to the left
    assert style_statistics(lean)["trunk_lean"] > base["trunk_lean"] + 5.0


def test_cadence_counts_alternating_steps_and_ignores_tremor():
    t = np.arange(100) / 20.0  # 5 s
    j = np.zeros((100, 22, 3))
    j[:, J["L_hip"], 0], j[:, J["R_hip"], 0] = 0.1, -0.1
    j[:, J["L_foot"], 1] = 0.05 * np.maximum(np.sin(2 * np.pi * 1.0 * t), 0)  # one stride per second
    j[:, J["R_foot"], 1] = 0.05 * np.maximum(-np.sin(2 * np.pi * 1.0 * t), 0)
    assert cadence(j) == pytest.approx(2.0, abs=0.25)  # two steps per stride
    still = np.zeros((100, 22, 3))
    still[:, J["L_foot"], 1] = 0.002 * np.sin(2 * np.pi * 3 * t)
    assert cadence(still) == 0.0


def test_every_defining_statistic_exists_and_bad_shapes_are_named():
    assert set(STYLE_STATISTIC.values()) <= set(STATISTICS)
    with pytest.raises(ValueError, match=r"\[T >= 2, 22, 3\]"):
        style_statistics(np.zeros((10, 21, 3)))


def _feet(h: list[float]) -> np.ndarray:
    """Joints whose left-minus-right foot height is ``h`` per frame (everything else at 0)."""
    j = np.zeros((len(h), 22, 3))
    j[:, J["L_foot"], 1] = h
    return j


def test_cadence_counts_sign_changes_around_the_clips_own_median_and_divides_by_its_duration():
    # a limp-like offset (0.125 m) around which the feet alternate; the first half-step goes down
    wave = [0.125 - 0.05] * 10 + [0.125 + 0.05] * 10 + [0.125 - 0.05] * 10 + [0.125 + 0.05] * 10
    assert cadence(_feet(wave)) == pytest.approx(3 / 2.0)  # 3 changes in 40 frames = 2 s
    assert cadence(_feet(wave), fps=40.0) == pytest.approx(3 / 1.0)


def test_cadence_hysteresis_is_strict_and_applies_after_the_3_frame_smoothing():
    exact = [0.0625] * 10 + [-0.0625] * 10 + [0.0625] * 10 + [-0.0625] * 10  # dyadic: smoothing keeps the plateaus
    assert cadence(_feet(exact), hysteresis=0.0625) == 0.0  # at the threshold is not past it
    small = [0.012] * 10 + [-0.012] * 10 + [0.012] * 10 + [-0.012] * 10
    assert cadence(_feet(small)) == pytest.approx(1.5)  # plateaus of 0.012 clear 0.01 after a mean of 3
    # in 3 frames the smoothing (zero padded) flattens +, -, + below the threshold
    assert cadence(_feet([0.05, -0.05, 0.05])) == 0.0


def test_a_foot_that_only_returns_to_the_middle_takes_no_step():
    """Inside the hysteresis band is no side: up, middle, up is one state, not two steps."""
    assert cadence(_feet([0.05] * 5 + [0.0] * 30 + [0.05] * 5)) == 0.0  # median 0: +, middle, +
    assert cadence(_feet([-0.05] * 5 + [0.0] * 30 + [-0.05] * 5)) == 0.0


def _posed(frames: int = 4) -> np.ndarray:
    """A still pose facing +z (left hip at +x) whose every statistic is known by hand."""
    j = np.zeros((frames, 22, 3))
    j[:, J["L_hip"]], j[:, J["R_hip"]] = (0.1, 1.0, 0.0), (-0.1, 1.0, 0.0)
    j[:, J["pelvis"]] = (0.0, 0.9, 0.0)
    j[:, J["neck"]] = (0.1, 1.4, 0.3)  # spine (0.1, 0.5, 0.3): leans left and bends forward, by different angles
    j[:, J["head"]] = (0.1, 1.6, 0.3)
    j[:, J["L_shoulder"]], j[:, J["R_shoulder"]] = (0.2, 1.4, 0.0), (-0.2, 1.4, 0.0)
    j[:, J["L_wrist"]], j[:, J["R_wrist"]] = (0.4, 1.2, 0.3), (-0.3, 1.0, 0.2)
    j[:, J["L_ankle"]], j[:, J["R_ankle"]] = (0.2, 0.08, 0.05), (-0.15, 0.1, -0.05)
    # the knees' forward offsets are larger than their heights, so reading the wrong axis shows
    j[:, J["L_knee"]], j[:, J["R_knee"]] = (0.1, 0.5, 0.7), (-0.1, 0.45, 0.9)
    return j


def test_each_statistic_of_a_hand_built_pose_has_its_hand_computed_value():
    stats = style_statistics(_posed())
    expected = {"pelvis_height": 0.9, "wrist_above_head": 1.2 - 1.6, "arms_forward": (0.3 + 0.2) / 2,
                "trunk_lean": np.degrees(np.arctan2(0.1, 0.5)), "forward_bend": np.degrees(np.arctan2(0.3, 0.5)),
                "stance_width": 0.35, "knee_height": 0.5 - 0.08, "arm_span": 0.7, "cadence": 0.0}
    assert set(stats) == set(expected)
    for name, value in expected.items():
        assert stats[name] == pytest.approx(value, abs=1e-12), name


def test_the_statistics_are_read_in_float64_from_float32_joints_and_need_two_frames():
    j = _posed() + np.linspace(0, 1e-3, 4)[:, None, None] * np.array([1.0, 0.3, -0.7])  # uneven frames
    j32 = j.astype(np.float32)
    want = style_statistics(j32.astype(np.float64))
    got = style_statistics(j32)
    assert all(got[k] == want[k] for k in want)  # bit for bit: the float32 input is upcast, not measured as is
    style_statistics(_posed(2))  # two frames are enough
    with pytest.raises(ValueError, match=r"expected joints \[T >= 2, 22, 3\], found \(1, 22, 3\)"):
        style_statistics(_posed(1))


def test_a_frame_whose_hips_coincide_on_the_ground_has_no_direction_and_no_nan():
    j = _posed()
    j[1, J["R_hip"]] = j[1, J["L_hip"]] + (0.0, -0.05, 0.0)  # one hip above the other: no across direction
    stats = style_statistics(j)
    assert all(np.isfinite(v) for v in stats.values())
    assert stats["stance_width"] == pytest.approx(0.35 * 3 / 4, abs=1e-12)  # that frame measures 0 across


def test_cadence_smooths_clips_of_exactly_three_frames():
    # smoothed (zero padded): 0, -0.1, -0.2; around its median -0.1: +0.1, 0, -0.1 -> one change in 3 frames
    assert cadence(_feet([0.3, -0.3, -0.3])) == pytest.approx(1 / (3 / 20))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_either_side_must_pass_the_threshold_strictly(sign):
    """Plateaus at exactly the threshold on one side and clearly past it on the other (median 0): only the
    clear side is a state, so there is no change; a non-strict comparison on either side would count 3."""
    at, past = sign * 0.0625, -sign * 0.125
    h = ([0.0] * 10 + [at] * 10 + [0.0] * 10 + [past] * 10) * 2
    assert cadence(_feet(h), hysteresis=0.0625) == 0.0
    assert cadence(_feet([2 * v for v in h]), hysteresis=0.0625) == pytest.approx(3 / (80 / 20))
