"""Stick-figure rendering of (T, 22, 3) joints with Pillow: a PNG strip of key frames and a GIF.

The camera is a fixed oblique orthographic view (yaw 30 degrees, pitch 15 degrees) framed on the
whole clip, so frames in a strip share one scale and the travel of the root is visible.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ..fileio import save_image
from ..motion.skeleton import FPS, NUM_JOINTS, PARENTS

_LEFT = {1, 4, 7, 10, 13, 16, 18, 20}
_RIGHT = {2, 5, 8, 11, 14, 17, 19, 21}
_COLOURS = {"left": (214, 69, 65), "right": (52, 101, 164), "centre": (40, 40, 40)}


def _project(joints: np.ndarray, yaw_deg: float = 30.0, pitch_deg: float = 15.0) -> np.ndarray:
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    x, y, z = joints[..., 0], joints[..., 1], joints[..., 2]
    xr = np.cos(yaw) * x + np.sin(yaw) * z
    zr = -np.sin(yaw) * x + np.cos(yaw) * z
    yr = np.cos(pitch) * y - np.sin(pitch) * zr
    return np.stack([xr, yr], axis=-1)


def _check(joints: np.ndarray) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or len(joints) == 0:
        raise ValueError(f"joints: expected shape (T, {NUM_JOINTS}, 3) with T >= 1, found {joints.shape}")
    return joints


def _draw_pose(draw: ImageDraw.ImageDraw, pts: np.ndarray, floor_y: float, width: int) -> None:
    draw.line([(0, floor_y), (width, floor_y)], fill=(190, 190, 190), width=1)
    for child in range(1, NUM_JOINTS):
        parent = PARENTS[child]
        side = "left" if child in _LEFT else "right" if child in _RIGHT else "centre"
        draw.line([tuple(pts[parent]), tuple(pts[child])], fill=_COLOURS[side], width=3)
    head = pts[15]
    draw.ellipse([head[0] - 5, head[1] - 5, head[0] + 5, head[1] + 5], outline=_COLOURS["centre"], width=2)


def _frames(joints: np.ndarray, size: int, follow_root: bool) -> list[Image.Image]:
    if follow_root:
        # Strips show posture, not travel: centre every pose on its own root on the floor plane.
        joints = joints - joints[:, :1] * np.array([1.0, 0.0, 1.0])
    proj = _project(joints)
    lo, hi = proj.reshape(-1, 2).min(0), proj.reshape(-1, 2).max(0)
    floor = _project(np.zeros((1, 1, 3)))[0, 0, 1]
    lo[1] = min(lo[1], floor)
    scale = 0.85 * size / max(float((hi - lo).max()), 1e-6)
    centre = (lo + hi) / 2
    images = []
    for p in proj:
        pts = np.empty_like(p)
        pts[:, 0] = size / 2 + (p[:, 0] - centre[0]) * scale
        pts[:, 1] = size / 2 - (p[:, 1] - centre[1]) * scale
        floor_px = size / 2 - (floor - centre[1]) * scale
        img = Image.new("RGB", (size, size), (255, 255, 255))
        _draw_pose(ImageDraw.Draw(img), pts, floor_px, size)
        images.append(img)
    return images


def strip_image(joints: np.ndarray, n_frames: int = 8, size: int = 160) -> Image.Image:
    """``n_frames`` evenly spaced poses side by side, as an image."""
    joints = _check(joints)
    idx = np.linspace(0, len(joints) - 1, min(n_frames, len(joints))).round().astype(int)
    tiles = _frames(joints[idx], size, follow_root=True)
    strip = Image.new("RGB", (size * len(tiles), size), (255, 255, 255))
    for k, tile in enumerate(tiles):
        strip.paste(tile, (k * size, 0))
    return strip


def render_strip(joints: np.ndarray, path: str | Path, n_frames: int = 8, size: int = 160) -> Path:
    """Write a PNG of ``n_frames`` evenly spaced poses side by side; returns the path."""
    strip = strip_image(joints, n_frames, size)
    path = Path(path)
    save_image(strip, path)
    return path


def render_gif(joints: np.ndarray, path: str | Path, size: int = 240, fps: int = FPS) -> Path:
    """Write an animated GIF of the whole clip at ``fps``; returns the path."""
    joints = _check(joints)
    frames = _frames(joints, size, follow_root=False)
    path = Path(path)
    save_image(frames[0], path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return path


def gif_bytes(joints: np.ndarray, size: int = 160, step: int = 1, fps: float = FPS) -> bytes:
    """An animated GIF of every ``step``-th frame as bytes in memory (played at the clip's real speed)."""
    joints = _check(joints)
    if step < 1:
        raise ValueError(f"gif_bytes: step must be >= 1, found {step}")
    frames = _frames(joints[::step], size, follow_root=False)
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:],
                   duration=max(int(round(1000 * step / fps)), 20), loop=0)
    return buf.getvalue()
