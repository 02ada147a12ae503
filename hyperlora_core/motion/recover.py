"""HumanML3D 263-d features -> joint positions (the dataset's ``recover_from_ric``, docs/design.md §3).

Integrates the half-angle root yaw velocity to a y-rotation and the root-frame linear velocity to
a root path, then places the root-relative (ric) joint positions around it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import quaternion as Q
from .skeleton import FEATURE_DIM, NUM_JOINTS

if TYPE_CHECKING:  # torch is imported lazily: numpy-only users (readers, Ray tasks) skip its 2 s import
    import torch


def _check_features(features: np.ndarray) -> np.ndarray:
    features = np.asarray(features, dtype=np.float64)
    if features.ndim < 2 or features.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features: expected shape (..., T, {FEATURE_DIM}), found {features.shape}")
    return features


def recover_root(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root rotation quaternions (..., T, 4) and root positions (..., T, 3)."""
    features = _check_features(features)
    angle = np.zeros(features.shape[:-1])
    angle[..., 1:] = features[..., :-1, 0]
    angle = np.cumsum(angle, axis=-1)
    quat = np.zeros(features.shape[:-1] + (4,))
    quat[..., 0] = np.cos(angle)
    quat[..., 2] = np.sin(angle)
    pos = np.zeros(features.shape[:-1] + (3,))
    pos[..., 1:, 0] = features[..., :-1, 1]
    pos[..., 1:, 2] = features[..., :-1, 2]
    pos = np.cumsum(Q.qrot(Q.qinv(quat), pos), axis=-2)
    pos[..., 1] = features[..., 3]
    return quat, pos


def features_to_joints(features: np.ndarray) -> np.ndarray:
    """(..., T, 263) features -> (..., T, 22, 3) joint positions, float32."""
    quat, root = recover_root(features)
    features = np.asarray(features, dtype=np.float64)
    ric = features[..., 4 : 4 + (NUM_JOINTS - 1) * 3].reshape(features.shape[:-1] + (NUM_JOINTS - 1, 3))
    rot = np.broadcast_to(Q.qinv(quat)[..., None, :], ric.shape[:-1] + (4,))
    pos = Q.qrot(rot, ric)
    pos[..., 0] += root[..., None, 0]
    pos[..., 2] += root[..., None, 2]
    return np.concatenate([root[..., None, :], pos], axis=-2).astype(np.float32)


def features_to_joints_torch(features: "torch.Tensor", lengths: "torch.Tensor | None" = None) -> "torch.Tensor":
    """Differentiable, batched ``recover_from_ric``: (B, T, 263) -> (B, T, 22, 3).

    Frames at or past each clip's length are zeroed; integration is causal, so padding never
    changes the frames before it.
    """
    import torch

    from . import quaternion_torch as QT

    if features.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features: expected last dim {FEATURE_DIM}, found {tuple(features.shape)}")
    rot_vel = features[..., 0]
    angle = torch.cumsum(torch.nn.functional.pad(rot_vel[..., :-1], (1, 0)), dim=-1)
    zeros = torch.zeros_like(angle)
    quat = torch.stack([torch.cos(angle), zeros, torch.sin(angle), zeros], dim=-1)
    step = torch.nn.functional.pad(features[..., :-1, 1:3], (0, 0, 1, 0))
    step3 = torch.stack([step[..., 0], torch.zeros_like(step[..., 0]), step[..., 1]], dim=-1)
    root = torch.cumsum(QT.qrot(QT.qinv(quat), step3), dim=-2)
    root = torch.stack([root[..., 0], features[..., 3], root[..., 2]], dim=-1)
    ric = features[..., 4 : 4 + (NUM_JOINTS - 1) * 3].reshape(features.shape[:-1] + (NUM_JOINTS - 1, 3))
    pos = QT.qrot(QT.qinv(quat)[..., None, :], ric)
    offset = torch.stack([root[..., 0], torch.zeros_like(root[..., 0]), root[..., 2]], dim=-1)
    joints = torch.cat([root[..., None, :], pos + offset[..., None, :]], dim=-2)
    if lengths is not None:
        frames = torch.arange(features.shape[-2], device=features.device)
        mask = frames[None, :] < lengths.to(features.device)[:, None]
        joints = joints * mask[..., None, None].to(joints.dtype)
    return joints
