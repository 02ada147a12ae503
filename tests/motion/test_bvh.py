"""BVH export math (``hyperlora_core.motion.bvh``): write -> parse with the ``bvh`` package -> forward
kinematics written here from the BVH definition -> the clip's joints again.

Measured (6 decimals in the file): max 2.3e-6 m on the real HumanML3D clip (float32 joints), 1.5e-6 m
on the rigid synthetic clip below; the tests allow 1e-5 m (``RIGID_TOL``).
"""
from __future__ import annotations

import numpy as np
import pytest
from bvh import Bvh

from hyperlora_core.motion import bvh as B
from hyperlora_core.motion import quaternion as Q
from hyperlora_core.motion.skeleton import BONE_LENGTHS, JOINT_NAMES, PARENTS

RIGID_TOL = 1e-5  # metres


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    a = np.deg2rad(degrees)
    c, s, one, zero = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    rows = {"X": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
            "Y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
            "Z": [[c, -s, zero], [s, c, zero], [zero, zero, one]]}[axis]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


def replay(text: str) -> tuple[list[str], np.ndarray, Bvh]:
    """Joint names and (T, J, 3) positions of a BVH file: every channel as listed, left to right."""
    doc = Bvh(text)
    frames = np.array(doc.frames, dtype=np.float64)
    names, glob, pos, col = doc.get_joints_names(), {}, {}, 0
    for name in names:
        channels = doc.joint_channels(name)
        offset = np.array(doc.joint_offset(name))
        rot = np.broadcast_to(np.eye(3), (len(frames), 3, 3))
        move = np.zeros((len(frames), 3))
        for k, ch in enumerate(channels):
            if ch.endswith("rotation"):
                rot = rot @ _axis_rotation(ch[0], frames[:, col + k])
            else:
                move[:, "XYZ".index(ch[0])] = frames[:, col + k]
        col += len(channels)
        parent = doc.joint_parent(name)
        if parent is None:
            pos[name], glob[name] = offset + move, rot
        else:
            p = parent.name
            pos[name] = pos[p] + glob[p] @ offset + move
            glob[name] = glob[p] @ rot
    assert col == frames.shape[1]
    return names, np.stack([pos[n] for n in names], axis=1), doc


def _by_index(names: list[str], positions: np.ndarray) -> np.ndarray:
    return positions[:, [names.index(n) for n in JOINT_NAMES]]


def _rigid_walk(frames: int = 120, seed: int = 0) -> np.ndarray:
    """A clip on a true hierarchy (one rotation per joint for all its children): a sway that turns a full
    circle (yaw through ±90° and ±180°), with a pelvis and spine3 layout that is not axis-aligned."""
    rng = np.random.default_rng(seed)
    offsets = B.REST * BONE_LENGTHS[:, None]
    offsets[[1, 2, 3]] += [[0.0, -0.06, -0.01], [0.0, -0.06, -0.01], [0.0, 0.0, -0.03]]
    offsets[[12, 13, 14]] += [[0.0, 0.0, 0.02], [0.0, 0.05, -0.01], [0.0, 0.05, -0.01]]
    t = np.arange(frames) / 20.0
    angle = 0.6 * np.sin(2 * np.pi * t[:, None] + rng.uniform(0, 6, 22))
    local = Q.qfrom_axis_angle(rng.normal(size=(1, 22, 3)), angle)
    local[:, 0] = Q.qmul(Q.qyrot(2 * np.pi * t / t[-1]), local[:, 0])
    root = np.stack([np.sin(t), 0.9 + 0.02 * np.sin(4 * np.pi * t), np.cos(t)], axis=-1)
    motion = B.BvhMotion(offsets, root, Q.quat_to_matrix(local))
    return motion.positions()


def test_euler_angles_of_a_known_rotation():
    # Ry(30°) Rx(-20°) Rz(45°): the BVH order "Yrotation Xrotation Zrotation" reads it back as (30, -20, 45).
    q = Q.qmul(Q.qmul(Q.qyrot(np.deg2rad(30.0)), Q.qfrom_axis_angle([1.0, 0, 0], np.deg2rad(-20.0))),
               Q.qfrom_axis_angle([0, 0, 1.0], np.deg2rad(45.0)))
    np.testing.assert_allclose(B.matrix_to_euler(Q.quat_to_matrix(q), "YXZ"), [30.0, -20.0, 45.0], atol=1e-9)
    np.testing.assert_allclose(B.euler_to_matrix([0.0, 0.0, 90.0], "YXZ") @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_round_trip_in_every_order_including_gimbal_lock(order):
    rng = np.random.default_rng(1)
    angles = rng.uniform(-179, 179, size=(500, 3))
    angles[:, 1] = rng.uniform(-89, 89, size=500)
    angles[:5, 1] = [90.0, -90.0, 90.0, -90.0, 89.9999999]
    m = _axis_rotation(order[0], angles[:, 0]) @ _axis_rotation(order[1], angles[:, 1]) @ _axis_rotation(
        order[2], angles[:, 2])
    np.testing.assert_allclose(B.euler_to_matrix(angles, order), m, atol=1e-12)
    back = B.matrix_to_euler(m, order)
    np.testing.assert_allclose(B.euler_to_matrix(back, order), m, atol=1e-9)
    np.testing.assert_allclose(back[5:], angles[5:], atol=1e-7)


def test_a_rigid_clip_comes_back_from_the_written_file():
    joints = _rigid_walk()
    text = B.to_bvh(joints)
    names, positions, doc = replay(text)
    assert names == [JOINT_NAMES[j] for j in B.HIERARCHY_ORDER] and len(names) == 22
    assert doc.nframes == len(joints) and doc.frame_time == pytest.approx(0.05)
    assert doc.joint_channels("pelvis") == ["Xposition", "Yposition", "Zposition", "Yrotation", "Zrotation",
                                            "Xrotation"]
    assert doc.joint_channels("L_knee") == ["Zrotation", "Yrotation", "Xrotation"]
    assert doc.joint_channels("L_elbow") == ["Zrotation", "Xrotation", "Yrotation"]
    assert all(doc.joint_parent(JOINT_NAMES[j]).name == JOINT_NAMES[PARENTS[j]] for j in range(1, 22))
    err = np.linalg.norm(_by_index(names, positions) - joints, axis=-1).max()
    assert err < RIGID_TOL, f"max {err:.3g} m"
    assert B.max_error(joints) < 1e-9


def test_one_euler_order_for_every_joint_also_comes_back():
    joints = _rigid_walk(frames=30)
    names, positions, doc = replay(B.to_bvh(joints, order="ZXY"))
    assert {tuple(doc.joint_channels(n)[-3:]) for n in names} == {("Zrotation", "Xrotation", "Yrotation")}
    assert np.linalg.norm(_by_index(names, positions) - joints, axis=-1).max() < RIGID_TOL


def test_curves_stay_smooth_through_a_full_turn_and_a_deep_knee_bend():
    """The root turns 360° (its yaw runs on past ±180° instead of jumping); a leg that flexes at the hip
    and bends the knee by 130° gives the knee one X curve (the bone axis Y is the middle channel)."""
    frames = 120
    t = np.linspace(0.0, 1.0, frames)
    local = np.broadcast_to(np.eye(3), (frames, 22, 3, 3)).copy()
    local[:, 0] = Q.quat_to_matrix(Q.qyrot(2 * np.pi * t))
    local[:, 1] = Q.quat_to_matrix(Q.qfrom_axis_angle([1.0, 0, 0], -np.deg2rad(80.0) * np.sin(np.pi * t)))
    local[:, 4] = Q.quat_to_matrix(Q.qfrom_axis_angle([1.0, 0, 0], np.deg2rad(130.0) * np.sin(np.pi * t) ** 2))
    joints = B.BvhMotion(B.REST * BONE_LENGTHS[:, None],
                         np.stack([t, np.full(frames, 0.9), t], axis=-1), local).positions()
    names, positions, doc = replay(B.to_bvh(joints))
    assert np.linalg.norm(_by_index(names, positions) - joints, axis=-1).max() < RIGID_TOL
    values = np.array(doc.frames, dtype=np.float64)
    yaw = values[:, 3]
    assert np.ptp(yaw) > 350 and np.abs(np.diff(yaw)).max() < 5
    knee = values[:, [doc.get_joint_channels_index("L_knee") + k for k in range(3)]]  # Z, Y, X
    assert np.abs(knee[:, 2]).max() == pytest.approx(130.0, abs=0.1) and np.abs(knee[:, :2]).max() < 1e-4


def test_the_middle_angle_stays_off_gimbal_lock_for_swings_below_180_degrees():
    """The solve turns a bone by a swing about an axis normal to it: with the bone axis in the middle of
    the order, the middle angle reaches ±90° only for a 180° swing."""
    rng = np.random.default_rng(3)
    for order, bone in (("ZYX", 1), ("ZXY", 0), ("YZX", 2)):
        axis = rng.normal(size=(2000, 3))
        axis[:, bone] = 0.0
        m = Q.quat_to_matrix(Q.qfrom_axis_angle(axis, np.deg2rad(rng.uniform(0, 150, 2000))))
        assert np.abs(B.matrix_to_euler(m, order)[:, 1]).max() < 70


def test_a_real_humanml3d_clip_comes_back_from_the_written_file(fixtures_dir):
    joints = np.load(fixtures_dir / "humanml3d" / "new_joints" / "012314.npy")
    names, positions, _ = replay(B.to_bvh(joints))
    err = np.linalg.norm(_by_index(names, positions) - joints, axis=-1).max()
    assert err < RIGID_TOL, f"max {err:.3g} m"  # 2.3e-6 measured


def test_a_fully_folded_knee_still_comes_back():
    joints = _rigid_walk(frames=8)
    thigh = joints[:, 4] - joints[:, 1]
    joints[:, 7] = joints[:, 4] - thigh / np.linalg.norm(thigh, axis=-1, keepdims=True) * 0.43  # shin along the thigh
    joints[:, 10] = joints[:, 7] + [0.0, 0.0, 0.14]
    names, positions, _ = replay(B.to_bvh(joints))
    assert np.linalg.norm(_by_index(names, positions) - joints, axis=-1).max() < RIGID_TOL


def test_max_error_reports_what_a_non_rigid_clip_loses(synthetic_joints):
    """The conftest motions turn each bone on its own, so the pelvis's and spine3's children do not keep
    their layout: no BVH holds that, and ``max_error`` says by how much (the file agrees with it)."""
    joints = synthetic_joints(0)
    names, positions, _ = replay(B.to_bvh(joints))
    err = np.linalg.norm(_by_index(names, positions) - joints, axis=-1).max()
    assert 1e-3 < B.max_error(joints) == pytest.approx(err, abs=1e-5)


def test_bad_joint_arrays_are_refused():
    with pytest.raises(ValueError, match="expected shape"):
        B.solve(np.zeros((4, 21, 3)))
    with pytest.raises(ValueError, match="NaN"):
        B.solve(np.full((4, 22, 3), np.nan))
    with pytest.raises(ValueError, match="permutation"):
        B.to_bvh(_rigid_walk(frames=2), order="XXZ")
