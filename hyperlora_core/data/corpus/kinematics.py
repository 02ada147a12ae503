"""Pose assembly on the exact target skeleton: body controls -> (T, 22, 3) joint positions.

Every joint is placed as ``parent + BONE_LENGTHS[child] * unit_direction``, so bone lengths are the
target skeleton's by construction, whatever the controls are. Directions come from a rest pose
(bone directions of the SMPL template, which look like a person, unlike the axis-aligned raw offsets
of the feature processing) turned by per-segment rotations, and from analytic two-bone IK for the
limbs: legs reach world ankle targets (that is what keeps planted feet still), arms reach wrist targets
given in the chest frame. Everything is vectorised over frames.

Body frame: x points to the person's left, y up, z forward (HumanML3D faces +z at frame 0).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...motion.skeleton import BONE_LENGTHS, NUM_JOINTS


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


# Rest-pose bone directions (child joint -> direction from its parent), body frame, from the
# proportions of the SMPL neutral template. Only directions are used; lengths are BONE_LENGTHS.
_REST = {
    1: (0.070, -0.091, -0.007), 2: (-0.068, -0.091, -0.004),  # hips
    3: (-0.002, 0.109, -0.027), 6: (0.005, 0.135, 0.001), 9: (0.001, 0.053, 0.025),  # spine
    12: (-0.003, 0.214, -0.043), 15: (0.005, 0.065, 0.051),  # neck, head
    13: (0.079, 0.122, -0.034), 14: (-0.082, 0.119, -0.039),  # collars
    16: (0.091, 0.031, -0.009), 17: (-0.096, 0.033, -0.009),  # shoulders
}
REST_DIRS = {k: _unit(np.array(v, dtype=np.float64)) for k, v in _REST.items()}

LEG = {0: (1, 4, 7, 10), 1: (2, 5, 8, 11)}  # side -> (hip, knee, ankle, toe); 0 = left, 1 = right
ARM = {0: (13, 16, 18, 20), 1: (14, 17, 19, 21)}  # side -> (collar, shoulder, elbow, wrist)
THIGH = np.array([BONE_LENGTHS[4], BONE_LENGTHS[5]])
SHIN = np.array([BONE_LENGTHS[7], BONE_LENGTHS[8]])
FOOT = np.array([BONE_LENGTHS[10], BONE_LENGTHS[11]])
UPPER_ARM = np.array([BONE_LENGTHS[18], BONE_LENGTHS[19]])
FOREARM = np.array([BONE_LENGTHS[20], BONE_LENGTHS[21]])
LEG_REACH = THIGH + SHIN
ARM_REACH = UPPER_ARM + FOREARM
SIDE_SIGN = np.array([1.0, -1.0])  # +x is the left side
SPINE_WEIGHTS = (0.3, 0.4, 0.3)  # share of the spine bend taken by spine1, spine2, spine3


def rot_x(a: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about x; positive tips +y towards +z (a forward bend)."""
    a = np.asarray(a, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(a.shape + (3, 3))


def rot_y(a: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about y; positive turns +z towards +x (a turn to the person's left)."""
    a = np.asarray(a, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(a.shape + (3, 3))


def rot_z(a: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about z; positive tips +y towards -x (a lean to the person's right)."""
    a = np.asarray(a, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(a.shape + (3, 3))


def body_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Yaw, then forward bend (pitch), then lean to the left (roll > 0) in the bent frame."""
    return rot_y(yaw) @ rot_x(pitch) @ rot_z(-np.asarray(roll))


def apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 3) by matrices (..., 3, 3), broadcasting."""
    return np.einsum("...ij,...j->...i", rot, v)


def two_bone_ik(root: np.ndarray, target: np.ndarray, pole: np.ndarray, a: float, b: float,
                max_reach: float = 0.9999) -> tuple[np.ndarray, np.ndarray]:
    """Middle and end joint of a two-bone limb of lengths ``a``, ``b`` reaching for ``target``.

    The limb bends towards ``pole`` (a direction). A target out of reach is pulled onto the
    reachable shell along the root-target line, so the result always has exact bone lengths.
    """
    d = target - root
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    u = d / np.maximum(dist, 1e-9)
    dist = np.clip(dist, abs(a - b) + 1e-4, max_reach * (a + b))
    w = pole - (pole * u).sum(-1, keepdims=True) * u
    # A pole parallel to the limb leaves no bend plane: fall back to any perpendicular.
    fallback = np.cross(u, np.array([1.0, 0.0, 0.0]))
    bad = np.linalg.norm(w, axis=-1, keepdims=True) < 1e-6
    w = _unit(np.where(bad, fallback, w))
    along = (a * a - b * b + dist * dist) / (2.0 * dist)
    across = np.sqrt(np.maximum(a * a - along * along, 0.0))
    mid = root + u * along + w * across
    end = root + u * dist
    return mid, end


@dataclass
class Controls:
    """Per-frame body controls (all arrays have T rows). Angles in radians.

    ``root`` is the pelvis position; ``yaw``/``pelvis_pitch``/``pelvis_roll`` orient the pelvis.
    ``spine_*`` is the total bend of spine1..spine3 relative to the pelvis, ``neck_*`` that of the
    neck and head relative to the chest. ``shrug`` (T, 2) raises each collar (negative drops it),
    ``collar_fwd`` (T, 2) rounds the shoulders forward. ``ankle`` (T, 2, 3) are world ankle targets
    (left, right), ``foot_dir`` (T, 2, 3) world unit ankle->toe directions, ``knee_pole`` (T, 2, 3)
    world directions the knees bend towards. ``wrist`` (T, 2, 3) are wrist targets relative to the
    shoulder in the chest frame, ``elbow_pole`` (T, 2, 3) chest-frame elbow directions;
    ``arm_gravity`` (T, 2) in [0, 1] moves each arm's frame from the chest towards the upright
    heading frame (1: the arm hangs with gravity however the torso bends).
    """

    root: np.ndarray
    yaw: np.ndarray
    pelvis_pitch: np.ndarray
    pelvis_roll: np.ndarray
    spine_pitch: np.ndarray
    spine_roll: np.ndarray
    spine_twist: np.ndarray
    neck_pitch: np.ndarray
    neck_roll: np.ndarray
    neck_twist: np.ndarray
    shrug: np.ndarray
    collar_fwd: np.ndarray
    ankle: np.ndarray
    foot_dir: np.ndarray
    knee_pole: np.ndarray
    wrist: np.ndarray
    elbow_pole: np.ndarray
    arm_gravity: np.ndarray


def pelvis_rotation(c: Controls) -> np.ndarray:
    return body_rotation(c.yaw, c.pelvis_pitch, c.pelvis_roll)


def hip_positions(root: np.ndarray, pelvis_rot: np.ndarray) -> np.ndarray:
    """(T, 2, 3) world hip joints for a pelvis at ``root`` with orientation ``pelvis_rot``."""
    offs = np.stack([REST_DIRS[1] * BONE_LENGTHS[1], REST_DIRS[2] * BONE_LENGTHS[2]])
    return root[:, None, :] + np.einsum("tij,sj->tsi", pelvis_rot, offs)


def assemble(c: Controls) -> np.ndarray:
    """(T, 22, 3) float64 joint positions with exact target bone lengths."""
    n = len(c.root)
    out = np.zeros((n, NUM_JOINTS, 3))
    out[:, 0] = c.root
    rp = pelvis_rotation(c)

    def place(child: int, parent: int, rot: np.ndarray, direction: np.ndarray | None = None) -> None:
        d = REST_DIRS[child] if direction is None else direction
        out[:, child] = out[:, parent] + BONE_LENGTHS[child] * apply(rot, d)

    # Legs: hips from the pelvis, knees and ankles from IK, toes along the foot direction.
    hips = hip_positions(c.root, rp)
    for side, (hip, knee, ankle, toe) in LEG.items():
        out[:, hip] = hips[:, side]
        k, a = two_bone_ik(hips[:, side], c.ankle[:, side], c.knee_pole[:, side], THIGH[side], SHIN[side])
        out[:, knee], out[:, ankle] = k, a
        out[:, toe] = a + FOOT[side] * _unit(c.foot_dir[:, side])

    # Spine: the bend is shared by three segments; the pelvis->spine1 bone takes the first share.
    rot = rp
    for w, (child, parent) in zip(SPINE_WEIGHTS, ((3, 0), (6, 3), (9, 6))):
        rot = rot @ body_rotation(w * c.spine_twist, w * c.spine_pitch, w * c.spine_roll)
        place(child, parent, rot)
    chest = rot
    neck_rot = chest @ body_rotation(0.5 * c.neck_twist, 0.5 * c.neck_pitch, 0.5 * c.neck_roll)
    place(12, 9, neck_rot)
    place(15, 12, neck_rot @ body_rotation(0.5 * c.neck_twist, 0.5 * c.neck_pitch, 0.5 * c.neck_roll))

    # Shoulder girdle: a shrug turns the collar about the forward axis, rounding about vertical.
    heading = rot_y(c.yaw)
    for side, (collar, shoulder, elbow, wrist) in ARM.items():
        sign = SIDE_SIGN[side]
        girdle = chest @ rot_z(sign * c.shrug[:, side]) @ rot_y(-sign * c.collar_fwd[:, side])
        place(collar, 9, girdle)
        place(shoulder, collar, girdle)
        s = out[:, shoulder]
        # Arms given partly in the gravity (heading) frame hang down even when the torso bends.
        g = c.arm_gravity[:, side, None]
        target = s + (1 - g) * apply(chest, c.wrist[:, side]) + g * apply(heading, c.wrist[:, side])
        pole = (1 - g) * apply(chest, c.elbow_pole[:, side]) + g * apply(heading, c.elbow_pole[:, side])
        e, w = two_bone_ik(s, target, pole, UPPER_ARM[side], FOREARM[side])
        out[:, elbow], out[:, wrist] = e, w
    return out
