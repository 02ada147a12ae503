"""features -> joints -> features and joints -> features -> joints are consistent."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.motion import canonicalize, features_to_joints, joints_to_features
from hyperlora_core.motion.skeleton import BONE_LENGTHS, FEATURE_SLICES, bone_lengths, TARGET_OFFSETS
from hyperlora_core.motion.features import retarget_to_target_skeleton


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_features_recover_the_canonical_joints(synthetic_joints, seed):
    joints = synthetic_joints(seed)
    features = joints_to_features(joints)
    assert features.shape == (len(joints) - 1, 263) and features.dtype == np.float32
    np.testing.assert_allclose(features_to_joints(features), canonicalize(joints)[:-1], atol=1e-4)


@pytest.mark.parametrize("seed", [4, 5])
def test_reprocessing_recovered_joints_is_stable(synthetic_joints, seed):
    """Away from the smoothing tail, processing what we recovered gives the same features back."""
    features = joints_to_features(synthetic_joints(seed, frames=160))
    again = joints_to_features(features_to_joints(features))
    head = slice(0, len(again) - 70)
    for name, sl in FEATURE_SLICES.items():
        err = np.abs(again[head, sl] - features[head, sl]).max()
        assert err < 1e-4, f"{name}: {err:.3g}"


def test_canonical_clip_faces_plus_z_on_the_floor_at_the_origin(synthetic_joints):
    joints = canonicalize(synthetic_joints(7))
    assert abs(joints[..., 1].min()) < 1e-9
    np.testing.assert_allclose(joints[0, 0, [0, 2]], 0.0, atol=1e-9)
    across = (joints[0, 2] - joints[0, 1]) + (joints[0, 17] - joints[0, 16])
    forward = np.cross([0.0, 1.0, 0.0], across)
    assert forward[2] > 0 and abs(forward[0]) < 1e-9 * np.linalg.norm(forward) + 1e-9


def test_retarget_gives_target_bone_lengths_and_keeps_bone_directions(synthetic_joints):
    source = synthetic_joints(8) * 1.17  # a taller person with the same pose
    out = retarget_to_target_skeleton(source)
    np.testing.assert_allclose(bone_lengths(out)[:, 1:], np.broadcast_to(BONE_LENGTHS[1:], (len(out), 21)), atol=1e-9)
    from hyperlora_core.motion.skeleton import PARENTS
    d_src = source[:, 1:] - source[:, PARENTS[1:]]
    d_out = out[:, 1:] - out[:, PARENTS[1:]]
    cos = (d_src * d_out).sum(-1) / np.linalg.norm(d_src, axis=-1) / np.linalg.norm(d_out, axis=-1)
    assert cos.min() > 1 - 1e-9
    assert TARGET_OFFSETS.shape == (22, 3)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((10, 21, 3)), "expected shape"),
        (np.zeros((1, 22, 3)), "at least 2 frames"),
        (np.full((5, 22, 3), np.nan), "NaN"),
    ],
)
def test_bad_joint_arrays_are_rejected_with_a_reason(bad, message):
    with pytest.raises(ValueError, match=message):
        joints_to_features(bad)


def test_bad_feature_arrays_are_rejected_with_a_reason():
    with pytest.raises(ValueError, match="expected shape"):
        features_to_joints(np.zeros((10, 262)))
