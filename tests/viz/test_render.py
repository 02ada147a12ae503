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
