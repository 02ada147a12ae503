"""Global joint positions -> HumanML3D 263-d features (the dataset's ``process_file``, docs/design.md §3).

Reproduces the reference processing including its quirks, so that features we compute from joints
match the released ``new_joint_vecs``: the joint-rotation forward direction is built from
``(L_hip - R_hip) + (R_sh - L_sh)`` and Gaussian-smoothed (sigma 20); the frame-0 facing step uses
``(R_hip - L_hip) + (R_sh - L_sh)``; the root rotation of frame 0 is the identity.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from . import quaternion as Q
from .skeleton import (
    CONTACT_VELOCITY_THRESHOLD,
    FACE_JOINTS,
    FOOT_LEFT,
    FOOT_RIGHT,
    FORWARD_SMOOTH_SIGMA,
    KINEMATIC_CHAINS,
    LEG_SCALE_JOINTS,
    NUM_JOINTS,
    PARENTS,
    RAW_OFFSETS,
    TARGET_OFFSETS,
)

_UP = np.array([0.0, 1.0, 0.0])
_FRONT = np.array([0.0, 0.0, 1.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _check_joints(joints: np.ndarray, min_frames: int = 2) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints: expected shape (T, {NUM_JOINTS}, 3), found {joints.shape}")
    if joints.shape[0] < min_frames:
        raise ValueError(f"joints: expected at least {min_frames} frames, found {joints.shape[0]}")
    if not np.isfinite(joints).all():
        raise ValueError("joints: found NaN or inf values")
    return joints


def root_quaternions(joints: np.ndarray, smooth: bool) -> np.ndarray:
    """Per-frame root rotation that turns the body's (quirky) forward direction to +z.

    Frame 0 is the identity, as in the reference inverse kinematics.
    """
    r_hip, l_hip, r_sh, l_sh = FACE_JOINTS
    # The reference unpacks FACE_JOINTS as (l_hip, r_hip, ...) here: hips enter with the
    # opposite sign from the shoulders. Kept on purpose: released data was made this way.
    across = (joints[:, l_hip] - joints[:, r_hip]) + (joints[:, r_sh] - joints[:, l_sh])
    forward = np.cross(_UP, _unit(across))
    if smooth:
        forward = gaussian_filter1d(forward, FORWARD_SMOOTH_SIGMA, axis=0, mode="nearest")
    forward = _unit(forward)
    root = Q.qbetween(forward, np.broadcast_to(_FRONT, forward.shape))
    root[0] = np.array([1.0, 0.0, 0.0, 0.0])
    return root


def inverse_kinematics(joints: np.ndarray, smooth_forward: bool) -> np.ndarray:
    """Local joint quaternions (T, 22, 4) that pose the rest skeleton like ``joints``.

    Each chain starts from the root rotation (also for the arm chains that branch at spine3),
    matching the reference ``Skeleton.inverse_kinematics_np``.
    """
    root = root_quaternions(joints, smooth_forward)
    quats = np.zeros(joints.shape[:-1] + (4,))
    quats[:, 0] = root
    for chain in KINEMATIC_CHAINS:
        acc = root
        for parent, child in zip(chain[:-1], chain[1:]):
            u = np.broadcast_to(RAW_OFFSETS[child], (len(joints), 3))
            v = _unit(joints[:, child] - joints[:, parent])
            local = Q.qmul(Q.qinv(acc), Q.qbetween(u, v))
            quats[:, child] = local
            acc = Q.qmul(acc, local)
    return quats


def forward_kinematics(quats: np.ndarray, root_pos: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Joint positions from local quaternions, root positions and per-joint offsets (22, 3)."""
    joints = np.zeros(quats.shape[:-1] + (3,))
    joints[:, 0] = root_pos
    for chain in KINEMATIC_CHAINS:
        acc = quats[:, 0]
        for parent, child in zip(chain[:-1], chain[1:]):
            acc = Q.qmul(acc, quats[:, child])
            joints[:, child] = Q.qrot(acc, np.broadcast_to(offsets[child], (len(quats), 3))) + joints[:, parent]
    return joints


def retarget_to_target_skeleton(joints: np.ndarray) -> np.ndarray:
    """Uniform-skeleton retarget: same bone directions, target bone lengths, root scaled by leg ratio.

    The scale is the ratio of the target to source right-leg length (|knee offset| max + |ankle offset| max
    over axes, as in the reference ``uniform_skeleton``), measured on frame 0.
    """
    joints = _check_joints(joints, min_frames=1)
    src_len = np.linalg.norm(joints[0, 1:] - joints[0, PARENTS[1:]], axis=-1)
    src_offsets = np.zeros((NUM_JOINTS, 3))
    src_offsets[1:] = RAW_OFFSETS[1:] * src_len[:, None]
    k, a = LEG_SCALE_JOINTS
    src_leg = np.abs(src_offsets[k]).max() + np.abs(src_offsets[a]).max()
    tgt_leg = np.abs(TARGET_OFFSETS[k]).max() + np.abs(TARGET_OFFSETS[a]).max()
    scale = tgt_leg / max(src_leg, 1e-12)
    quats = inverse_kinematics(joints, smooth_forward=False)
    return forward_kinematics(quats, joints[:, 0] * scale, TARGET_OFFSETS)


def foot_contacts(positions: np.ndarray, threshold: float = CONTACT_VELOCITY_THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
    """(T-1, 2) left and right contact flags: squared per-frame displacement below ``threshold``."""
    def detect(ids: tuple[int, int]) -> np.ndarray:
        disp = positions[1:, list(ids)] - positions[:-1, list(ids)]
        return ((disp**2).sum(-1) < threshold).astype(np.float64)

    return detect(FOOT_LEFT), detect(FOOT_RIGHT)


def canonicalize(joints: np.ndarray) -> np.ndarray:
    """Retarget, put on the floor, move frame-0 root to the origin and face +z at frame 0."""
    positions = retarget_to_target_skeleton(joints)
    positions[:, :, 1] -= positions[:, :, 1].min()
    first = positions[0]
    positions = positions - first[0] * np.array([1.0, 0.0, 1.0])
    r_hip, l_hip, r_sh, l_sh = FACE_JOINTS
    across = _unit((first[r_hip] - first[l_hip]) + (first[r_sh] - first[l_sh]))
    forward = _unit(np.cross(_UP, across))
    face = Q.qbetween(forward, _FRONT)
    return Q.qrot(np.broadcast_to(face, positions.shape[:-1] + (4,)), positions)


def joints_to_features(joints: np.ndarray, feet_threshold: float = CONTACT_VELOCITY_THRESHOLD) -> np.ndarray:
    """(T, 22, 3) global joint positions -> (T-1, 263) HumanML3D features, float32.

    Implements the full HumanML3D processing (motion_process.py ``process_file``).
    """
    joints = _check_joints(joints)
    positions = canonicalize(joints)
    global_positions = positions
    feet_l, feet_r = foot_contacts(positions, feet_threshold)

    quats = inverse_kinematics(positions, smooth_forward=True)
    root = quats[:, 0]
    cont6d = Q.quat_to_cont6d(quats)

    root_vel = Q.qrot(root[1:], positions[1:, 0] - positions[:-1, 0])
    root_step = Q.qmul(root[1:], Q.qinv(root[:-1]))
    # arcsin of the y-part is half the yaw step: recover_from_ric integrates it as a half-angle.
    root_ang_vel = np.arcsin(np.clip(root_step[:, 2:3], -1.0, 1.0))

    ric = positions.copy()
    ric[..., 0] -= positions[:, 0:1, 0]
    ric[..., 2] -= positions[:, 0:1, 2]
    ric = Q.qrot(np.broadcast_to(root[:, None], ric.shape[:-1] + (4,)), ric)

    n = len(positions) - 1
    local_vel = Q.qrot(
        np.broadcast_to(root[:-1, None], (n, NUM_JOINTS, 4)),
        global_positions[1:] - global_positions[:-1],
    )
    data = np.concatenate(
        [
            root_ang_vel,
            root_vel[:, [0, 2]],
            ric[:-1, 0, 1:2],
            ric[:-1, 1:].reshape(n, -1),
            cont6d[:-1, 1:].reshape(n, -1),
            local_vel.reshape(n, -1),
            feet_l,
            feet_r,
        ],
        axis=-1,
    )
    return data.astype(np.float32)
