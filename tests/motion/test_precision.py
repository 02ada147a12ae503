"""The motion math computes in float64 whatever the caller passes: a float32 clip (what the models and the
shards hold) gives bit for bit the result of its float64 upcast, and its inputs are checked by name."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.motion import features_to_joints, joints_to_features, retarget_to_target_skeleton
from hyperlora_core.motion import quaternion as Q
from hyperlora_core.motion.recover import recover_root

RNG = np.random.default_rng(11)
Q32 = RNG.normal(size=(6, 4)).astype(np.float32)
V32 = RNG.normal(size=(6, 3)).astype(np.float32)
W32 = RNG.normal(size=(6, 3)).astype(np.float32)
A32 = RNG.uniform(-3, 3, size=6).astype(np.float32)

CASES = {
    "qnormalize": (Q.qnormalize, (Q32,)),
    "qmul, first argument": (Q.qmul, (Q32, Q32[::-1].astype(np.float64))),
    "qmul, second argument": (Q.qmul, (Q32[::-1].astype(np.float64), Q32)),
    "qrot, quaternion": (Q.qrot, (Q32, V32.astype(np.float64))),
    "qrot, vector": (Q.qrot, (Q32.astype(np.float64), V32)),
    "qbetween, first vector": (Q.qbetween, (V32, W32.astype(np.float64))),
    "qbetween, second vector": (Q.qbetween, (V32.astype(np.float64), W32)),
    "qfrom_axis_angle, axis": (Q.qfrom_axis_angle, (V32, A32.astype(np.float64))),
    "qfrom_axis_angle, angle": (Q.qfrom_axis_angle, (V32.astype(np.float64), A32)),
}


@pytest.mark.parametrize("name", CASES)
def test_quaternion_helpers_upcast_float32_inputs(name):
    fn, args = CASES[name]
    got = fn(*args)
    want = fn(*(np.asarray(a, np.float64) for a in args))
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, want)


def test_axis_angle_normalises_each_axis_of_a_batch_on_its_own():
    axes = np.array([[0.0, 3.0, 0.0], [0.5, 0.0, 0.0], [1.0, 1.0, 1.0]])
    batch = Q.qfrom_axis_angle(axes, np.array([0.4, -1.0, 2.0]))
    for i, angle in enumerate([0.4, -1.0, 2.0]):
        np.testing.assert_allclose(batch[i], Q.qfrom_axis_angle(axes[i], angle), atol=1e-15)
    np.testing.assert_allclose(batch[0], [np.cos(0.2), 0.0, np.sin(0.2), 0.0], atol=1e-15)  # |axis| 3 -> unit y
    np.testing.assert_allclose(np.linalg.norm(batch, axis=-1), 1.0, atol=1e-15)


def test_features_and_joints_are_computed_from_the_float64_upcast(synthetic_joints):
    j32 = synthetic_joints(4, frames=30).astype(np.float32)
    f = joints_to_features(j32)
    np.testing.assert_array_equal(f, joints_to_features(j32.astype(np.float64)))
    np.testing.assert_array_equal(retarget_to_target_skeleton(j32), retarget_to_target_skeleton(j32.astype(np.float64)))
    f32 = f.astype(np.float32)
    back = features_to_joints(f32)
    assert back.dtype == np.float32 and back.shape == (29, 22, 3)
    np.testing.assert_array_equal(back, features_to_joints(f32.astype(np.float64)))
    for got, want in zip(recover_root(f32), recover_root(f32.astype(np.float64))):
        np.testing.assert_array_equal(got, want)


def test_a_features_array_of_another_width_is_refused_by_name():
    with pytest.raises(ValueError, match=r"^features: expected shape \(\.\.\., T, 263\), found \(5, 262\)$"):
        features_to_joints(np.zeros((5, 262)))


def test_joint_input_checks_name_the_frames_and_the_bad_values(synthetic_joints):
    j = synthetic_joints(5, frames=3)
    assert joints_to_features(j[:2]).shape == (1, 263)  # two frames are one feature frame
    with pytest.raises(ValueError, match=r"^joints: expected at least 2 frames, found 1$"):
        joints_to_features(j[:1])
    assert retarget_to_target_skeleton(j[:1]).shape == (1, 22, 3)  # one frame is enough to retarget
    with pytest.raises(ValueError, match=r"^joints: expected at least 1 frames, found 0$"):
        retarget_to_target_skeleton(j[:0])
    bad = j.copy()
    bad[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match=r"^joints: found NaN or inf values$"):
        joints_to_features(bad)
    with pytest.raises(ValueError, match=r"^joints: expected shape \(T, 22, 3\), found \(3, 21, 3\)$"):
        joints_to_features(j[:, :21])


def test_clip_metrics_of_a_float32_clip_are_its_float64_upcasts(synthetic_joints):
    from hyperlora_core.motion import clip_metrics

    j32 = synthetic_joints(6, frames=40).astype(np.float32)
    got, want = clip_metrics(j32), clip_metrics(j32.astype(np.float64))
    assert all(got[k] == want[k] for k in want), (got, want)


def test_a_larger_skeleton_is_retargeted_with_its_root_path_scaled_down_by_the_leg_ratio(synthetic_joints):
    j = synthetic_joints(7, frames=12)
    big = 1.25 * j  # the same motion by a person a quarter larger: legs 1.25x, root path 1.25x
    np.testing.assert_allclose(retarget_to_target_skeleton(big), retarget_to_target_skeleton(j), atol=1e-9)


def test_a_foot_is_in_contact_only_below_the_threshold_and_the_threshold_reaches_the_features(synthetic_joints):
    from hyperlora_core.motion.features import foot_contacts

    pos = np.zeros((3, 22, 3))
    pos[:, 7, 0] = [0.0, 0.25, 0.5]  # left ankle: a squared step of exactly the threshold, 0.0625: not still
    pos[:, 10, 0] = [0.0, 0.125, 0.25]  # left toe: 0.015625, still; the right foot does not move
    left, right = foot_contacts(pos, threshold=0.0625)
    assert left.tolist() == [[0.0, 1.0], [0.0, 1.0]] and right.tolist() == [[1.0, 1.0], [1.0, 1.0]]
    assert left.dtype == right.dtype == np.float64
    j = synthetic_joints(8, frames=20)
    contacts = slice(259, 263)
    assert (joints_to_features(j, feet_threshold=1e9)[:, contacts] == 1.0).all()
    assert (joints_to_features(j, feet_threshold=0.0)[:, contacts] == 0.0).all()


def test_the_torch_twins_work_on_the_last_axis_of_batched_clips():
    import torch

    from hyperlora_core.motion import quaternion_torch as QT

    q = Q.qnormalize(RNG.normal(size=(2, 3, 4)))
    r = Q.qnormalize(RNG.normal(size=(2, 3, 4)))
    v = RNG.normal(size=(2, 3, 3))
    np.testing.assert_allclose(QT.qmul(torch.from_numpy(q), torch.from_numpy(r)).numpy(), Q.qmul(q, r), atol=1e-12)
    np.testing.assert_allclose(QT.qrot(torch.from_numpy(q), torch.from_numpy(v)).numpy(), Q.qrot(q, v), atol=1e-12)
