"""Per-clip joint metrics, on motions whose answer is known by construction."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.motion import (
    clip_metrics,
    foot_contact_ratio,
    foot_skating_ratio,
    ground_penetration,
    mean_jerk,
    mean_speed,
    root_path_length,
)


def _standing(frames: int = 41, height: float = 0.02) -> np.ndarray:
    joints = np.zeros((frames, 22, 3))
    joints[:, :, 1] = 1.0
    joints[:, [7, 8, 10, 11], 1] = height
    return joints


def _slide(joints: np.ndarray, foot: int, speed: float) -> np.ndarray:
    out = joints.copy()
    out[:, foot, 0] += np.arange(len(out)) * speed / 20.0
    return out


def test_planted_feet_never_skate():
    assert foot_skating_ratio(_standing()) == 0.0


def test_a_foot_sliding_on_the_floor_skates_every_step():
    assert foot_skating_ratio(_slide(_standing(), 10, speed=1.0)) == 1.0


def test_either_foot_counts_and_the_ratio_is_over_steps():
    joints = _standing(41)
    joints[20:, 11, 0] = np.arange(21) * 1.0 / 20  # right toe slides for the last 20 steps
    ratio = foot_skating_ratio(joints)
    # steps 20..39 move at 1 m/s; at both ends of that run the zero-padded 5-frame mean is
    # 3/5 m/s, still above 0.5, so all 20 of the 40 steps skate.
    assert ratio == 20 / 40


def test_slow_sliding_or_a_lifted_foot_is_not_skating():
    assert foot_skating_ratio(_slide(_standing(), 10, speed=0.4)) == 0.0
    assert foot_skating_ratio(_slide(_standing(height=0.2), 10, speed=2.0)) == 0.0


def test_a_step_counts_as_contact_only_when_the_foot_is_low_in_both_frames():
    sliding = _slide(_standing(frames=10), 10, speed=1.0)
    sliding[5, 10, 1] = 0.2  # lifted in frame 5: steps 4->5 and 5->6 are not on the floor
    assert foot_skating_ratio(sliding) == pytest.approx(7 / 9)


def test_the_thresholds_are_strict_at_5_cm_and_half_a_metre_per_second():
    # fps 8 and 1/16 m per frame: exactly 0.5 m/s (dyadic, so no rounding)
    at_speed = _standing(frames=10)
    at_speed[:, 10, 0] = np.arange(10) / 16.0
    assert foot_skating_ratio(at_speed, fps=8.0) == 0.0
    # just above it: the 5 middle steps of 9 (the zero-padded mean of the 2 at each end stays below 0.5)
    assert foot_skating_ratio(at_speed, fps=8.0 * 1.01) == pytest.approx(5 / 9)
    at_height = _slide(_standing(frames=10, height=0.05), 10, speed=1.0)
    assert foot_skating_ratio(at_height) == 0.0  # 0.05 m is not below 5 cm
    assert foot_skating_ratio(_slide(_standing(frames=10, height=0.0499), 10, speed=1.0)) == 1.0


def test_each_threshold_is_strict_on_its_own():
    """Cases where exactly one comparison sits on its threshold (fps 8 and dyadic steps, so every number is exact)."""
    joints = _standing(frames=6)
    joints[1:, 10, 0] = np.cumsum([1 / 8, 1 / 8, 1 / 16, 1 / 8, 1 / 8])  # speeds 1, 1, 0.5, 1, 1 m/s
    # zero-padded 5-step means: 0.5, 0.7, 0.9, 0.7, 0.5; only steps 1 and 3 have both above 0.5 m/s
    assert foot_skating_ratio(joints, fps=8.0) == pytest.approx(2 / 5)
    # a foot exactly at 5 cm in every other frame: no step has both of its frames below 5 cm
    alternating = _slide(_standing(frames=10), 10, speed=2.0)
    alternating[::2, 10, 1] = 0.05
    alternating[1::2, 10, 1] = 0.0
    assert foot_skating_ratio(alternating) == 0.0


def test_the_speed_is_planar_per_foot():
    joints = _standing(frames=10)
    joints[:, 10, 0] = joints[:, 10, 2] = np.arange(10) * 0.4 / 20.0  # 0.4 m/s in x and in z: 0.57 m/s planar
    assert foot_skating_ratio(joints) == pytest.approx(5 / 9)  # the middle steps (see above)
    joints[:, 10, 1] += np.arange(10) * 10.0  # vertical speed alone is not skating (and lifts the foot)
    assert foot_skating_ratio(joints) == 0.0


def test_the_5_frame_mean_is_zero_padded_at_the_ends():
    """Two steps of 0.7 m/s at the start: their 5-frame means with zero padding are 0.28 and 0.28, so no
    skating (mirrored padding would read 0.56 and count the first step)."""
    joints = _standing(frames=10)
    joints[1:, 10, 0] += 0.7 / 20.0
    joints[2:, 10, 0] += 0.7 / 20.0
    assert foot_skating_ratio(joints) == 0.0


def test_mean_jerk_is_the_third_difference_in_m_per_s3_averaged_over_joints_and_frames():
    t = np.arange(6) / 20.0
    joints = np.zeros((6, 22, 3))
    joints[:, 0, 0] = t**3  # a cubic: its third derivative is exactly 6 m/s^3, and so is its third difference
    assert mean_jerk(joints) == pytest.approx(6.0 / 22)  # one joint of 22 moves
    joints[:, :, 0] = t[:, None] ** 3
    assert mean_jerk(joints) == pytest.approx(6.0)
    assert mean_jerk(joints[:4]) == pytest.approx(6.0)  # four frames are enough for one third difference
    with pytest.raises(ValueError, match="at least 4 frames"):
        mean_jerk(joints[:3])


def test_clip_metrics_pass_the_frame_rate_to_every_rate_metric_and_leave_jerk_empty_below_4_frames():
    j = _slide(_slide(_standing(frames=10), 10, speed=0.8), 0, speed=0.5)  # a sliding foot and a moving root
    at10 = clip_metrics(j, fps=10.0)
    assert at10["foot_skating_ratio"] == foot_skating_ratio(j, 10.0) != foot_skating_ratio(j)
    assert at10["mean_speed"] == mean_speed(j, 10.0) == pytest.approx(mean_speed(j) / 2)
    assert at10["mean_jerk"] == mean_jerk(j, 10.0)
    assert clip_metrics(j[:4])["mean_jerk"] == mean_jerk(j[:4]) and np.isnan(clip_metrics(j[:3])["mean_jerk"])


def test_contact_and_penetration():
    joints = _standing(10)
    assert foot_contact_ratio(joints) == 1.0
    joints[:5, [7, 8, 10, 11], 1] = 0.3
    assert foot_contact_ratio(joints) == 0.5
    assert ground_penetration(joints) == 0.0
    joints[:, 0, 1] = -0.22
    assert ground_penetration(joints) == pytest.approx(0.01)


def test_root_path_speed_and_jerk_of_uniform_motion():
    joints = _standing(21)
    joints[:, :, 2] += np.arange(21)[:, None] * 0.05  # 1 m/s forward, constant velocity
    assert root_path_length(joints) == pytest.approx(1.0)
    assert mean_speed(joints) == pytest.approx(1.0)
    assert mean_jerk(joints) == pytest.approx(0.0, abs=1e-9)


def test_clip_metrics_names_every_schema_column():
    from schemas import CLIP_SHARD_SCHEMA

    metrics = clip_metrics(_standing())
    assert set(metrics) <= set(CLIP_SHARD_SCHEMA.names)
    assert all(np.isfinite(v) for v in metrics.values())


def test_real_clip_metrics_are_in_a_human_range(fixtures_dir):
    joints = np.load(fixtures_dir / "humanml3d" / "new_joints" / "012314.npy")
    m = clip_metrics(joints)
    assert 0.0 <= m["foot_skating_ratio"] < 0.3
    assert 0.3 < m["mean_speed"] < 2.0
    assert m["ground_penetration"] == 0.0


def test_metrics_reject_wrong_shapes():
    with pytest.raises(ValueError, match="expected shape"):
        foot_skating_ratio(np.zeros((10, 21, 3)))


def test_contact_and_penetration_take_a_single_frame_and_contact_is_strictly_below_5_cm():
    one = _standing(1)
    assert foot_contact_ratio(one) == 1.0 and ground_penetration(one) == 0.0
    at = _standing(4, height=0.05)  # every foot joint exactly at the threshold: not in contact
    assert foot_contact_ratio(at) == 0.0
    at[2, 11, 1] = 0.049
    assert foot_contact_ratio(at) == 0.25
    with pytest.raises(ValueError, match=r"joints: expected at least 2 frames, found 1"):
        root_path_length(one)


def test_the_root_path_is_the_roots_own_travel_on_the_floor_plane():
    joints = _standing(5)
    joints[:, 0, 0] = [0.0, 0.3, 0.3, 0.3, 0.3]  # 0.3 m sideways
    joints[:, 0, 2] = [0.0, 0.0, 0.4, 0.4, 0.4]  # then 0.4 m forward
    joints[:, 0, 1] = [1.0, 1.2, 0.8, 1.1, 0.9]  # a bobbing pelvis: height is no travel
    joints[:, 1, [0, 2]] = np.arange(5)[:, None] * 2.0  # another joint far away: not the root
    assert root_path_length(joints) == pytest.approx(0.7, abs=1e-12)
    assert mean_speed(joints, fps=10.0) == pytest.approx(0.7 * 10.0 / 4, abs=1e-12)
