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
