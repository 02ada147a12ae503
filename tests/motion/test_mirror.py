"""Mirroring swaps left and right and negates x, in joint space and in feature space alike."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hyperlora_core.motion import features_to_joints, joints_to_features, mirror_features, mirror_joints
from hyperlora_core.motion import quaternion as Q
from hyperlora_core.motion.mirror import _ROT6D_SIGNS
from hyperlora_core.motion.skeleton import JOINT_NAMES


def test_mirroring_twice_is_the_identity(synthetic_joints):
    joints = synthetic_joints(0)
    np.testing.assert_array_equal(mirror_joints(mirror_joints(joints)), joints)
    f = joints_to_features(joints)
    np.testing.assert_array_equal(mirror_features(mirror_features(f)), f)


def test_left_joints_land_where_right_joints_were(synthetic_joints):
    joints = synthetic_joints(1)
    m = mirror_joints(joints)
    for i, name in enumerate(JOINT_NAMES):
        twin = JOINT_NAMES.index(name.replace("L_", "#").replace("R_", "L_").replace("#", "R_"))
        np.testing.assert_allclose(m[:, i], joints[:, twin] * [-1, 1, 1])


@pytest.mark.parametrize("seed", [2, 3])
def test_mirrored_features_recover_the_mirrored_joints(synthetic_joints, seed):
    f = joints_to_features(synthetic_joints(seed))
    np.testing.assert_allclose(features_to_joints(mirror_features(f)), mirror_joints(features_to_joints(f)), atol=1e-5)


def test_contacts_move_to_the_other_foot():
    f = np.zeros((3, 263), dtype=np.float32)
    f[:, 259:] = [1.0, 1.0, 0.0, 0.0]  # left ankle and toe planted
    np.testing.assert_array_equal(mirror_features(f)[:, 259:], np.tile([0.0, 0.0, 1.0, 1.0], (3, 1)))


def test_root_yaw_velocity_and_sideways_velocity_change_sign(synthetic_joints):
    f = joints_to_features(synthetic_joints(5))
    m = mirror_features(f)
    np.testing.assert_array_equal(m[:, 0], -f[:, 0])
    np.testing.assert_array_equal(m[:, 1], -f[:, 1])
    np.testing.assert_array_equal(m[:, 2:4], f[:, 2:4])


@given(arrays(np.float64, (4,), elements=st.floats(-1, 1, allow_nan=False)).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_6d_sign_pattern_is_the_mirrored_rotation(q):
    m = Q.quat_to_matrix(Q.qnormalize(q))
    flip = np.diag([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(Q.matrix_to_cont6d(m) * _ROT6D_SIGNS, Q.matrix_to_cont6d(flip @ m @ flip), atol=1e-12)


def test_a_batch_of_clips_mirrors_clip_by_clip(synthetic_joints):
    clips = [joints_to_features(synthetic_joints(s, 20)) for s in (1, 2)]
    batch = mirror_features(np.stack(clips))
    assert batch.shape == (2,) + clips[0].shape
    for b, c in enumerate(clips):
        np.testing.assert_array_equal(batch[b], mirror_features(c))
    with pytest.raises(ValueError, match=r"^features: expected last dim 263, found \(19, 262\)$"):
        mirror_features(clips[0][:, :262])


def test_mirrored_joints_keep_their_dtype_and_a_wrong_shape_is_named(synthetic_joints):
    j32 = synthetic_joints(2).astype(np.float32)
    m = mirror_joints(j32)
    assert m.dtype == np.float32
    np.testing.assert_array_equal(m[..., 0], -j32[..., [JOINT_NAMES.index(n.replace("L_", "#").replace("R_", "L_")
                                                                        .replace("#", "R_")) for n in JOINT_NAMES], 0])
    with pytest.raises(ValueError, match=r"joints: expected shape \(\.\.\., 22, 3\), found \(5, 21, 3\)"):
        mirror_joints(np.zeros((5, 21, 3)))
