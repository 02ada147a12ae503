"""Left/right mirroring, as HumanML3D makes its ``M`` files: swap left and right joints, negate x.

``mirror_features`` mirrors a 263-d clip channel by channel, so that
``features_to_joints(mirror_features(f)) == mirror_joints(features_to_joints(f))``. The dataset's own
``M`` files mirror the raw positions before processing, so they also swap which bones get the
(slightly asymmetric) target lengths; a mirrored processed clip keeps its bones where they were.
"""
from __future__ import annotations

import numpy as np

from .skeleton import (
    CONTACTS,
    FEATURE_DIM,
    LOCAL_VEL,
    MIRROR_PERMUTATION,
    NUM_JOINTS,
    RIC,
    ROOT_LIN_VEL,
    ROOT_ROT_VEL,
    ROT6D,
)

_NEG_X = np.array([-1.0, 1.0, 1.0])
# A rotation R mirrors to M R M with M = diag(-1, 1, 1): column 0 becomes -M c0, column 1 M c1.
_ROT6D_SIGNS = np.array([1.0, -1.0, -1.0, -1.0, 1.0, 1.0])
# Joints 1..21 (the ric and rot6d channels have no root entry).
_NON_ROOT_PERMUTATION = MIRROR_PERMUTATION[1:] - 1


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """(..., 22, 3) positions mirrored across the x = 0 plane with left/right joints swapped."""
    joints = np.asarray(joints)
    if joints.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints: expected shape (..., {NUM_JOINTS}, 3), found {joints.shape}")
    return (joints[..., MIRROR_PERMUTATION, :] * _NEG_X).astype(joints.dtype)


def mirror_features(features: np.ndarray) -> np.ndarray:
    """(..., T, 263) features of the mirrored clip."""
    f = np.asarray(features)
    if f.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features: expected last dim {FEATURE_DIM}, found {f.shape}")
    out = f.copy()
    lead = f.shape[:-1]
    out[..., ROOT_ROT_VEL] = -f[..., ROOT_ROT_VEL]
    out[..., ROOT_LIN_VEL] = f[..., ROOT_LIN_VEL] * np.array([-1.0, 1.0])
    ric = f[..., RIC].reshape(lead + (NUM_JOINTS - 1, 3))
    out[..., RIC] = (ric[..., _NON_ROOT_PERMUTATION, :] * _NEG_X).reshape(lead + (-1,))
    rot = f[..., ROT6D].reshape(lead + (NUM_JOINTS - 1, 6))
    out[..., ROT6D] = (rot[..., _NON_ROOT_PERMUTATION, :] * _ROT6D_SIGNS).reshape(lead + (-1,))
    vel = f[..., LOCAL_VEL].reshape(lead + (NUM_JOINTS, 3))
    out[..., LOCAL_VEL] = (vel[..., MIRROR_PERMUTATION, :] * _NEG_X).reshape(lead + (-1,))
    contacts = f[..., CONTACTS]
    out[..., CONTACTS] = contacts[..., [2, 3, 0, 1]]
    return out
