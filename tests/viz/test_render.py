"""Stick-figure strips and GIFs are real images of the clip."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from hyperlora_core.viz import render_gif, render_strip


def test_strip_has_one_tile_per_pose_and_draws_something(synthetic_joints, tmp_path):
    path = render_strip(synthetic_joints(0), tmp_path / "s.png", n_frames=6, size=100)
    img = np.asarray(Image.open(path).convert("L"))
    assert img.shape == (100, 600)
    for k in range(6):
        assert (img[:, k * 100 : (k + 1) * 100] < 128).sum() > 50, f"tile {k} is empty"


def test_gif_has_every_frame(synthetic_joints, tmp_path):
    joints = synthetic_joints(1, frames=30)
    path = render_gif(joints, tmp_path / "a.gif", size=64)
    with Image.open(path) as img:
        assert img.n_frames == 30


def test_render_rejects_non_joint_arrays(tmp_path):
    with pytest.raises(ValueError, match="expected shape"):
        render_strip(np.zeros((10, 263)), tmp_path / "x.png")


def _standing(lean_deg: float = 0.0, heading_deg: float = 0.0, pelvis: float = 0.9) -> np.ndarray:
    """A rest-pose body of the target skeleton, its trunk leant towards its left by ``lean_deg`` and facing
    ``heading_deg`` (0 = +z), its root ``pelvis`` metres up: 10 identical frames."""
    from hyperlora_core.motion import quaternion as Q
    from hyperlora_core.motion.features import forward_kinematics
    from hyperlora_core.motion.skeleton import JOINT_INDEX, TARGET_OFFSETS

    quats = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (10, 22, 1))
    quats[:, 0] = Q.qyrot(np.full(10, np.radians(heading_deg)))
    # a lean towards the left hip (+x for a body facing +z) is a rotation about the forward axis
    lean = Q.qfrom_axis_angle(np.tile([0.0, 0.0, -1.0], (10, 1)), np.full(10, np.radians(lean_deg)))
    quats[:, JOINT_INDEX["spine1"]] = lean
    root = np.zeros((10, 3))
    root[:, 1] = pelvis
    return forward_kinematics(quats, root, TARGET_OFFSETS)


@pytest.mark.parametrize("heading", [0.0, 75.0, -140.0])
def test_body_aligned_turns_each_pose_to_face_the_camera_or_walk_right(heading):
    from hyperlora_core.motion.skeleton import JOINT_INDEX
    from hyperlora_core.viz.render import body_aligned

    body = _standing(heading_deg=heading)
    front, side = body_aligned(body, "front"), body_aligned(body, "side")
    hips = lambda j: j[:, JOINT_INDEX["L_hip"]] - j[:, JOINT_INDEX["R_hip"]]
    # facing +z, the left hip lies towards +x (a person facing you has their left on your right)
    np.testing.assert_allclose(hips(front)[:, 2], 0.0, atol=1e-9)
    assert (hips(front)[:, 0] > 0.1).all()
    # walking to the right of the picture (+x), the hip line runs along the camera's axis
    np.testing.assert_allclose(hips(side)[:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(front[:, 0, [0, 2]], 0.0, atol=1e-9)  # root on the origin of the floor
    np.testing.assert_allclose(front[..., 1], body[..., 1])  # heights untouched


def test_a_trunk_lean_shows_in_the_front_view_whatever_way_the_clip_faces(tmp_path):
    from hyperlora_core.motion.skeleton import JOINT_INDEX
    from hyperlora_core.viz.render import body_aligned

    for heading in (0.0, 90.0, 200.0):
        upright = body_aligned(_standing(0.0, heading), "front")
        leant = body_aligned(_standing(20.0, heading), "front")
        shift = leant[0, JOINT_INDEX["head"], 0] - upright[0, JOINT_INDEX["head"], 0]
        assert shift > 0.1, f"heading {heading}: the head moved {shift:.3f} m sideways on screen"


def test_a_pose_sheet_has_a_pose_per_view_and_one_scale_shows_a_crouch_lower():
    from hyperlora_core.viz.render import pose_sheet

    tall, low = _standing(pelvis=0.9), _standing(pelvis=0.6)
    a = np.asarray(pose_sheet(tall, n_frames=3, height=100, height_m=2.0, view_width=50).convert("L"))
    b = np.asarray(pose_sheet(low, n_frames=3, height=100, height_m=2.0, view_width=50).convert("L"))
    assert a.shape == (100, 300)
    for k in range(6):
        assert (a[:, k * 50:(k + 1) * 50] < 128).sum() > 20, f"view tile {k} is empty"
    top = lambda img: int(np.argmax((img[:, :50] < 128).any(axis=1)))  # first inked row from the top
    assert top(b) - top(a) >= 12, "0.3 m lower on a 2 m, 100 px scale must be about 14 px lower"
    # without a shared scale each sheet frames its own clip, and the crouch would not show
    own = [np.asarray(pose_sheet(j, n_frames=3, height=100, view_width=50).convert("L")) for j in (tall, low)]
    assert abs(top(own[1]) - top(own[0])) < 3


def test_bad_views_and_heights_are_refused():
    from hyperlora_core.viz.render import body_aligned, pose_sheet

    with pytest.raises(ValueError, match="view: expected one of front, side, found 'top'"):
        body_aligned(_standing(), "top")
    with pytest.raises(ValueError, match="views"):
        pose_sheet(_standing(), views=("front", "back"))
    with pytest.raises(ValueError, match="height_m"):
        pose_sheet(_standing(), height_m=0.0)
