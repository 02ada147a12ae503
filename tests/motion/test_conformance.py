"""Our HumanML3D processing agrees with the released dataset (real files in ../shared/fixtures)."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.motion import features_to_joints, joints_to_features
from hyperlora_core.motion import quaternion as Q
from hyperlora_core.motion.recover import recover_root
from hyperlora_core.motion.skeleton import BONE_LENGTHS, FEATURE_SLICES, LOCAL_VEL, bone_lengths

# Tolerance reached per slice when re-processing new_joints/012314 (measured 2026-12-13: every
# slice below 8e-6 max abs error, contacts exact). Bounds leave a little headroom.
SLICE_TOLERANCE = {
    "root_rot_vel": 1e-5,
    "root_lin_vel": 1e-5,
    "root_height": 1e-5,
    "ric": 1e-5,
    "rot6d": 2e-5,
    "local_vel": 1e-5,
    "contacts": 0.0,
}


@pytest.fixture(scope="module")
def clip(fixtures_dir):
    features = np.load(fixtures_dir / "humanml3d" / "new_joint_vecs" / "012314.npy")
    joints = np.load(fixtures_dir / "humanml3d" / "new_joints" / "012314.npy")
    return features, joints


def _with_last_frame(features: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Rebuild the frame that processing consumed: the last local velocity points to it."""
    quat, _ = recover_root(features)
    step = features[-1, LOCAL_VEL].reshape(22, 3)
    last = joints[-1] + Q.qrot(np.broadcast_to(Q.qinv(quat[-1]), (22, 4)), step)
    return np.concatenate([joints, last[None]], axis=0)


def test_features_to_joints_reproduces_released_joints(clip):
    features, joints = clip
    assert features_to_joints(features).shape == joints.shape
    np.testing.assert_allclose(features_to_joints(features), joints, atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", list(SLICE_TOLERANCE))
def test_joints_to_features_reproduces_released_features(clip, name):
    features, joints = clip
    ours = joints_to_features(_with_last_frame(features.astype(np.float64), joints.astype(np.float64)))
    assert ours.shape == features.shape
    err = np.abs(ours[:, FEATURE_SLICES[name]] - features[:, FEATURE_SLICES[name]]).max()
    assert err <= SLICE_TOLERANCE[name], f"{name}: max abs error {err:.3g}"


def test_without_the_consumed_frame_only_the_smoothing_tail_differs(clip):
    """Dropping the last frame changes the Gaussian-smoothed facing near the end, nowhere else."""
    features, joints = clip
    ours = joints_to_features(joints)
    head = slice(0, len(ours) - 70)  # beyond 3.5 sigma of the sigma-20 smoothing
    np.testing.assert_allclose(ours[head], features[: len(ours)][head], atol=2e-5, rtol=0)


def test_released_joints_sit_on_the_target_skeleton(clip):
    _, joints = clip
    np.testing.assert_allclose(bone_lengths(joints)[:, 1:], np.broadcast_to(BONE_LENGTHS[1:], (len(joints), 21)), atol=1e-5)
    assert abs(joints[..., 1].min()) < 1e-6


def test_100style_references_recover_to_plausible_poses(fixtures_dir):
    for name in ("030031", "031231"):
        features = np.load(fixtures_dir / "100style" / "new_joint_vecs" / f"{name}.npy")
        assert features.dtype == np.float64  # real 100STYLE data is stored this way
        joints = features_to_joints(features)
        assert np.abs(bone_lengths(joints)[:, 1:] - BONE_LENGTHS[1:]).max() < 1e-3
        assert abs(joints[..., 1].min()) < 1e-3
