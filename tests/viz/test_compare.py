"""Side-by-side previews: trails brighten with time, animations play every clip together, MP4 and GIF decode."""
from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from hyperlora_core.viz.compare import Panel, animation_frames, trail_image, write_animation


def _walk_along_x(joints: np.ndarray, metres: float) -> np.ndarray:
    out = joints - joints[:, :1] * np.array([1.0, 0.0, 1.0])
    out[..., 0] += np.linspace(0.0, metres, len(out))[:, None]
    return out


def _ink(img: np.ndarray) -> np.ndarray:
    return img.min(-1) < 250


def test_a_trail_brightens_from_the_first_pose_to_the_last(synthetic_joints):
    joints = _walk_along_x(synthetic_joints(0, frames=60), 4.0)
    img = np.asarray(trail_image([Panel("walk", joints)], poses=6, size=300)).astype(float)
    ink = _ink(img)
    cols = np.where(ink.any(0))[0]
    third = (cols.max() - cols.min()) // 3
    start = img[:, cols.min(): cols.min() + third][ink[:, cols.min(): cols.min() + third]].mean()
    end = img[:, cols.max() - third: cols.max()][ink[:, cols.max() - third: cols.max()]].mean()
    assert end > start + 40, f"the last poses ({end:.0f}) should be lighter than the first ({start:.0f})"


def test_a_trail_has_one_labelled_panel_per_clip_on_one_scale(synthetic_joints):
    tall = synthetic_joints(1, frames=40)
    short = tall * np.array([1.0, 0.5, 1.0])  # the same motion at half the height
    img = np.asarray(trail_image([Panel("tall", tall), Panel("short", short)], poses=4, size=200))
    assert img.shape[1] == 400
    heights = []
    for k in range(2):
        rows = np.where(_ink(img[20:, k * 200:(k + 1) * 200]).any(1))[0]
        heights.append(rows.max() - rows.min())
    assert heights[1] < 0.75 * heights[0], f"shared scale: the half-height clip drew {heights}"


def test_an_animation_plays_all_clips_together_and_holds_the_shorter_one(synthetic_joints):
    a, b = synthetic_joints(2, frames=30), synthetic_joints(3, frames=12)
    frames = animation_frames([Panel("a", a), Panel("b", b)], size=100, every=2)
    assert len(frames) == 15 and frames[0].size == (200, 118)
    last, held = np.asarray(frames[-1]), np.asarray(frames[7])
    assert np.array_equal(last[:, 100:], held[:, 100:]), "the 12-frame clip holds its last pose"
    assert not np.array_equal(last[:, :100], held[:, :100]), "the 30-frame clip goes on moving"


@pytest.mark.parametrize("suffix", ["gif", "mp4"])
def test_animations_decode_with_every_frame(synthetic_joints, tmp_path, suffix):
    frames = animation_frames([Panel("a", synthetic_joints(4, frames=20))], size=101)
    path = write_animation(frames, tmp_path / f"clip.{suffix}")
    if suffix == "gif":
        with Image.open(path) as img:
            assert img.n_frames == 20
    else:
        video = iio.imread(path)
        assert video.shape[0] == 20 and video.shape[1] % 2 == 0 and video.shape[2] % 2 == 0
        assert video.std() > 5, "the video is not blank"


def test_bad_animation_requests_name_the_problem(synthetic_joints, tmp_path):
    frames = animation_frames([Panel("a", synthetic_joints(5, frames=5))], size=50)
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_animation(frames, tmp_path / "clip.avi")
    with pytest.raises(ValueError, match="at least one clip"):
        animation_frames([])
