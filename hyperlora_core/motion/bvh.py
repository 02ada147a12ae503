"""SMPL-22 joint positions -> BVH text, for ``hyperlora export --format bvh`` (docs/design.md §5, §3).

One file per clip: the 22 joints of :data:`~.skeleton.JOINT_NAMES` as a BVH hierarchy (parents
:data:`~.skeleton.PARENTS`; the five leaves get a zero ``End Site``), metres, y up, one frame per clip
frame (``Frame Time`` 1 / fps, 0.05 s). The rest pose (all channels 0) is a T-pose facing +z: HumanML3D's
``RAW_OFFSETS`` directions, except that the arms point along ±x and the head up (``RAW_OFFSETS`` hangs the
arms down and points the head forward), the usual BVH rest pose. The root has ``Xposition Yposition
Zposition`` (the clip's pelvis position) and every joint three rotation channels, degrees, as BVH
defines them: the local matrix is the product of the channels' elementary rotations in the order listed
(``Zrotation Yrotation Xrotation`` -> ``Rz @ Ry @ Rx``), and a joint's global rotation places its
children's OFFSETs. The order is per joint (:data:`EULER_ORDERS`): the middle axis, the one that locks
at ±90°, is the axis of the joint's bone; the solved rotations swing about axes normal to it, so the
middle angle reaches ±90° only for a 180° swing (a knee bending forward is one X curve). The root has
its free yaw first and roll in the middle; first and last angles are unwrapped (no ±180° jumps).

Why rotations are solved from the joints, not taken from the features' 6-D rotations: HumanML3D's
``rot6d`` (``inverse_kinematics`` in ``features.py``) gives every *bone* its own world shortest arc from
the rest direction and starts the arm chains at the root, so the three bones leaving the pelvis (and
leaving spine3) turn independently — a BVH joint has one rotation for all its children. Generated
clips' ``rot6d`` is also predicted apart from the positions (``ric``) their joints come from: forward
kinematics of the embedded model's ``rot6d`` with the recovered root lands 5-10 cm (mean; max 0.3-0.5 m)
from the clips' joints, against 9 mm (mean) for the solve below (on real HumanML3D clips both agree
to 2e-6 m, but only the solve fits one rotation per joint). So the solve is: OFFSETs from the clip
itself (a bone's median length along its rest direction :data:`REST`; for the pelvis and spine3 the
median layout of their three children in a body frame fitted to them), then, parent first, each joint's
rotation: the least-squares (Kabsch) fit of its children's OFFSETs for the pelvis and spine3, else the
shortest arc in the parent's frame that aims the bone at the clip's child joint from where the BVH has
put the parent (a bone's direction error does not carry down the chain); leaves keep their
parent's rotation.

Measured (write with 6 decimals, parse with the ``bvh`` package, forward kinematics): a clip whose
skeleton is rigid (HumanML3D data) comes back to max 2.3e-6 m (``tests/motion/test_bvh.py``). A BVH
cannot hold bone lengths that change within a clip, nor a pelvis or spine3 whose children move apart:
the embedded model's clips (shins varying by up to 18 cm) come back to mean 9 mm, max 10.2 cm (ankles;
``tests/pipeline/test_export.py``), the embedded corpus (its neck bends apart from the collars) to max
1 cm. :func:`max_error` reports it per clip.
"""
from __future__ import annotations

import io

import numpy as np

from .skeleton import FPS, JOINT_NAMES, NUM_JOINTS, PARENTS, RAW_OFFSETS

__all__ = ["EULER_ORDERS", "HIERARCHY_ORDER", "REST", "BvhMotion", "euler_to_matrix", "matrix_to_euler",
           "max_error", "solve", "to_bvh"]

CHILDREN = tuple(tuple(int(c) for c in np.flatnonzero(PARENTS == j)) for j in range(NUM_JOINTS))
REST = RAW_OFFSETS.copy()  # unit bone directions of the rest pose: a T-pose
REST[15] = (0.0, 1.0, 0.0)
REST[[16, 18, 20]] = (1.0, 0.0, 0.0)
REST[[17, 19, 21]] = (-1.0, 0.0, 0.0)


def _euler_order(j: int) -> str:
    if j == 0:
        return "YZX"  # yaw first (any angle), roll in the middle (lying on the side is rare)
    if len(CHILDREN[j]) != 1:
        return "ZYX"  # spine3 (twist in the middle) and the leaves (always 0)
    return ("ZXY", "ZYX", "YZX")[int(np.argmax(np.abs(REST[CHILDREN[j][0]])))]  # the bone axis in the middle


EULER_ORDERS = tuple(_euler_order(j) for j in range(NUM_JOINTS))


def _depth_first(j: int = 0) -> tuple[int, ...]:
    return (j,) + tuple(k for c in CHILDREN[j] for k in _depth_first(c))


HIERARCHY_ORDER = _depth_first()  # joint order in the file and in every MOTION line
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _check_order(order: str) -> tuple[int, int, int]:
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"order: expected a permutation of 'XYZ', found {order!r}")
    return tuple(_AXIS[a] for a in order)  # type: ignore[return-value]


def _elementary(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m[..., axis, axis] = 1.0
    m[..., i, i], m[..., i, j], m[..., j, i], m[..., j, j] = c, -s, s, c
    return m


def euler_to_matrix(degrees: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles in degrees, listed in ``order`` -> (..., 3, 3): ``R_order[0] @ R_order[1] @ R_order[2]``."""
    axes = _check_order(order)
    rad = np.deg2rad(np.asarray(degrees, dtype=np.float64))
    m = _elementary(axes[0], rad[..., 0])
    for k in (1, 2):
        m = m @ _elementary(axes[k], rad[..., k])
    return m


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix`: (..., 3, 3) -> (..., 3) degrees, middle angle in [-90, 90].

    At gimbal lock (middle ±90°) the last angle is set to 0 and the first carries the rotation.
    """
    i, j, k = _check_order(order)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for the cyclic orders XYZ, YZX, ZXY
    m = np.asarray(m, dtype=np.float64)
    mid = np.arctan2(sign * m[..., i, k], np.hypot(m[..., j, k], m[..., k, k]))
    first = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    last = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    locked = np.hypot(m[..., j, k], m[..., k, k]) < 1e-9
    first = np.where(locked, np.arctan2(sign * m[..., k, j], m[..., j, j]), first)
    last = np.where(locked, 0.0, last)
    return np.rad2deg(np.stack([first, mid, last], axis=-1))


def _arc(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation matrices taking direction ``u`` (3,) to directions ``v`` (T, 3).

    A zero ``v`` gives the identity; opposite directions turn 180° about an axis normal to ``u``.
    """
    u = u / np.linalg.norm(u)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(n > 1e-12, v / np.maximum(n, 1e-12), u)
    w, axis = 1.0 + v @ u, np.cross(u, v)
    normal = np.cross(u, np.eye(3)[np.argmin(np.abs(u))])
    flip = w < 1e-9
    q = np.concatenate([np.where(flip, 0.0, w)[:, None], np.where(flip[:, None], normal, axis)], axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    qw, (x, y, z) = q[:, 0], q[:, 1:].T
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - qw * z), 2 * (x * z + qw * y),
        2 * (x * y + qw * z), 1 - 2 * (x * x + z * z), 2 * (y * z - qw * x),
        2 * (x * z - qw * y), 2 * (y * z + qw * x), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(-1, 3, 3)


def _fit(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Kabsch: per frame, the rotation R minimising sum_k |R a_k - b_tk|^2; a (K, 3), b (T, K, 3)."""
    u, _, vt = np.linalg.svd(np.einsum("ki,tkj->tij", a, b))
    d = np.sign(np.linalg.det(vt.transpose(0, 2, 1) @ u.transpose(0, 2, 1)))
    fix = np.ones(u.shape[:-1])
    fix[:, 2] = np.where(d == 0, 1.0, d)
    return vt.transpose(0, 2, 1) @ (fix[:, :, None] * u.transpose(0, 2, 1))


class BvhMotion:
    """A solved clip: ``offsets`` (22, 3), ``root`` (T, 3) positions, ``local`` (T, 22, 3, 3) rotations."""

    def __init__(self, offsets: np.ndarray, root: np.ndarray, local: np.ndarray):
        self.offsets, self.root, self.local = offsets, root, local

    def positions(self) -> np.ndarray:
        """Forward kinematics: (T, 22, 3) joint positions the BVH describes."""
        glob = np.empty_like(self.local)
        pos = np.empty(self.local.shape[:2] + (3,))
        for j in HIERARCHY_ORDER:
            p = PARENTS[j]
            if p < 0:
                glob[:, j], pos[:, j] = self.local[:, j], self.root
            else:
                glob[:, j] = glob[:, p] @ self.local[:, j]
                pos[:, j] = pos[:, p] + glob[:, p] @ self.offsets[j]
        return pos


def solve(joints: np.ndarray) -> BvhMotion:
    """(T, 22, 3) joint positions -> OFFSETs and per-frame local rotations (see the module docstring)."""
    x = np.asarray(joints, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (NUM_JOINTS, 3) or len(x) == 0:
        raise ValueError(f"joints: expected shape (T, {NUM_JOINTS}, 3) with T >= 1, found {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("joints: found NaN or inf values")
    offsets = np.zeros((NUM_JOINTS, 3))
    for p, kids in enumerate(CHILDREN):
        if len(kids) == 1:
            offsets[kids[0]] = REST[kids[0]] * np.median(np.linalg.norm(x[:, kids[0]] - x[:, p], axis=-1))
        elif kids:
            vec = x[:, kids] - x[:, p : p + 1]
            unit = vec / np.maximum(np.linalg.norm(vec, axis=-1, keepdims=True), 1e-12)
            body = _fit(REST[list(kids)], unit)  # a body frame whose axes follow the rest directions
            offsets[list(kids)] = np.median(np.einsum("tji,tkj->tki", body, vec), axis=0)
    T = len(x)
    glob = np.empty((T, NUM_JOINTS, 3, 3))
    local = np.empty_like(glob)
    pos = np.empty((T, NUM_JOINTS, 3))
    for j in HIERARCHY_ORDER:
        p = PARENTS[j]
        parent = glob[:, p] if p >= 0 else np.broadcast_to(np.eye(3), (T, 3, 3))
        pos[:, j] = x[:, 0] if p < 0 else pos[:, p] + parent @ offsets[j]
        kids = CHILDREN[j]
        if len(kids) > 1:
            glob[:, j] = _fit(offsets[list(kids)], x[:, kids] - pos[:, j : j + 1])
        elif kids:
            aim = np.einsum("tji,tj->ti", parent, x[:, kids[0]] - pos[:, j])  # in the parent's frame
            glob[:, j] = parent @ _arc(offsets[kids[0]], aim)
        else:
            glob[:, j] = parent
        local[:, j] = np.einsum("tji,tjk->tik", parent, glob[:, j])
    return BvhMotion(offsets, x[:, 0].copy(), local)


def max_error(joints: np.ndarray, motion: BvhMotion | None = None) -> float:
    """Largest distance (m) between ``joints`` and the joints their BVH describes (before rounding)."""
    motion = solve(joints) if motion is None else motion
    return float(np.linalg.norm(motion.positions() - np.asarray(joints, np.float64), axis=-1).max())


def to_bvh(joints: np.ndarray, fps: float = FPS, order: str | None = None, decimals: int = 6,
           motion: BvhMotion | None = None) -> str:
    """The BVH text of one clip of (T, 22, 3) joint positions in metres; ``order`` (e.g. ``"ZXY"``) puts
    every joint in one Euler order instead of :data:`EULER_ORDERS`."""
    motion = solve(joints) if motion is None else motion
    orders = EULER_ORDERS if order is None else (order,) * NUM_JOINTS
    for o in set(orders):
        _check_order(o)
    num = f"{{:.{decimals}f}}"
    out = io.StringIO()
    out.write("HIERARCHY\n")

    def joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        off = " ".join(num.format(v) for v in motion.offsets[j])
        rot = " ".join(f"{a}rotation" for a in orders[j])
        out.write(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {JOINT_NAMES[j]}\n{pad}{{\n{pad}\tOFFSET {off}\n")
        out.write(f"{pad}\tCHANNELS {'6 Xposition Yposition Zposition' if j == 0 else '3'} {rot}\n")
        for c in CHILDREN[j]:
            joint(c, depth + 1)
        if not CHILDREN[j]:
            zero = " ".join([num.format(0.0)] * 3)
            out.write(f"{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET {zero}\n{pad}\t}}\n")
        out.write(f"{pad}}}\n")

    joint(0, 0)
    angles = np.stack([matrix_to_euler(motion.local[:, j], orders[j]) for j in HIERARCHY_ORDER], axis=1)
    for k in (0, 2):  # first and last angles may wrap by 360 without changing the matrix: keep curves smooth
        angles[..., k] = np.unwrap(angles[..., k], period=360.0, axis=0)
    frames = np.concatenate([motion.root, angles.reshape(len(angles), -1)], axis=-1)
    frames = np.round(frames, decimals) + 0.0  # no "-0.000000"
    out.write(f"MOTION\nFrames: {len(frames)}\nFrame Time: {1.0 / fps:.6f}\n")
    np.savetxt(out, frames, fmt=f"%.{decimals}f")
    return out.getvalue()
