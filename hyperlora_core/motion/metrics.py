"""Per-clip joint-space metrics on (T, 22, 3) positions in metres, y up, 20 fps.

``foot_skating_ratio`` is the GMD / SMooDi definition used in the paper's Table 1 (docs/design.md §6).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from .skeleton import FEET, FOOT_LEFT, FOOT_RIGHT, FPS, NUM_JOINTS

SKATE_HEIGHT = 0.05  # m
SKATE_SPEED = 0.5  # m/s
SKATE_WINDOW = 5  # frames
CONTACT_HEIGHT = 0.05  # m, for the contact ratio


def _joints(joints: np.ndarray, min_frames: int = 2) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints: expected shape (T, {NUM_JOINTS}, 3), found {joints.shape}")
    if joints.shape[0] < min_frames:
        raise ValueError(f"joints: expected at least {min_frames} frames, found {joints.shape[0]}")
    return joints


def foot_skating_ratio(joints: np.ndarray, fps: float = FPS) -> float:
    """Fraction of the T-1 frame steps where either foot (joints 10, 11) skates.

    A foot skates in a step when it is below 5 cm in both frames, its planar speed exceeds
    0.5 m/s, and the 5-frame mean of that speed (zero-padded at the ends) also exceeds 0.5 m/s.
    """
    feet = _joints(joints)[:, list(FEET)]
    speed = np.linalg.norm(feet[1:, :, [0, 2]] - feet[:-1, :, [0, 2]], axis=-1) * fps
    mean_speed = uniform_filter1d(speed, size=SKATE_WINDOW, axis=0, mode="constant", origin=0)
    height = feet[:, :, 1]
    contact = (height[:-1] < SKATE_HEIGHT) & (height[1:] < SKATE_HEIGHT)
    skating = contact & (speed > SKATE_SPEED) & (mean_speed > SKATE_SPEED)
    return float(np.logical_or(skating[:, 0], skating[:, 1]).mean())


def foot_contact_ratio(joints: np.ndarray) -> float:
    """Fraction of frames where at least one foot joint (ankles or toes) is within 5 cm of the floor."""
    j = _joints(joints, min_frames=1)
    ids = list(FOOT_LEFT + FOOT_RIGHT)
    return float((j[:, ids, 1] < CONTACT_HEIGHT).any(axis=1).mean())


def ground_penetration(joints: np.ndarray, floor: float = 0.0) -> float:
    """Mean depth (m) below the floor over all joints and frames; 0 for a clip that stays above it."""
    j = _joints(joints, min_frames=1)
    return float(np.clip(floor - j[..., 1], 0.0, None).mean())


def mean_jerk(joints: np.ndarray, fps: float = FPS) -> float:
    """Mean magnitude of the third time derivative of joint positions (m/s^3)."""
    j = _joints(joints, min_frames=4)
    jerk = (j[3:] - 3 * j[2:-1] + 3 * j[1:-2] - j[:-3]) * fps**3
    return float(np.linalg.norm(jerk, axis=-1).mean())


def root_path_length(joints: np.ndarray) -> float:
    """Distance (m) the root travels on the floor plane."""
    root = _joints(joints)[:, 0, [0, 2]]
    return float(np.linalg.norm(np.diff(root, axis=0), axis=-1).sum())


def mean_speed(joints: np.ndarray, fps: float = FPS) -> float:
    """Mean planar root speed (m/s)."""
    j = _joints(joints)
    return root_path_length(j) * fps / (len(j) - 1)


def clip_metrics(joints: np.ndarray, fps: float = FPS) -> dict[str, float]:
    """All per-clip metrics, keyed by the column names of the clip shard schema."""
    return {
        "foot_skating_ratio": foot_skating_ratio(joints, fps),
        "foot_contact_ratio": foot_contact_ratio(joints),
        "ground_penetration": ground_penetration(joints),
        "mean_jerk": mean_jerk(joints, fps) if len(joints) >= 4 else float("nan"),
        "root_path_length": root_path_length(joints),
        "mean_speed": mean_speed(joints, fps),
    }
