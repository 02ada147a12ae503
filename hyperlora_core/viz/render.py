"""Stick-figure rendering of (T, 22, 3) joints with Pillow: a PNG strip of key frames and a GIF.

The default camera is a fixed oblique orthographic view (yaw 30 degrees, pitch 15 degrees) framed on the
whole clip, so frames in a strip share one scale and the travel of the root is visible.

:func:`pose_sheet` shows posture instead: each pose turned about its own root so that the body faces the
camera (``front``) or walks to the right of the picture (``side``), drawn on a fixed scale in metres. A
camera fixed in the world sees a sideways style (a trunk lean, a wide stance) only when the clip happens to
face it; a body-aligned front view always shows them, and the side view shows what lies along the walk
(arms held forward, a forward bend, a knee lift).
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ..fileio import save_image
from ..motion.skeleton import FPS, JOINT_INDEX, NUM_JOINTS, PARENTS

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


def _draw_pose(draw: ImageDraw.ImageDraw, pts: np.ndarray, floor_y: float, width: int, x0: float = 0.0,
               bone: int = 3, head_r: int = 5) -> None:
    draw.line([(x0, floor_y), (x0 + width, floor_y)], fill=(190, 190, 190), width=1)
    for child in range(1, NUM_JOINTS):
        parent = PARENTS[child]
        side = "left" if child in _LEFT else "right" if child in _RIGHT else "centre"
        draw.line([tuple(pts[parent]), tuple(pts[child])], fill=_COLOURS[side], width=bone)
    head = pts[15]
    draw.ellipse([head[0] - head_r, head[1] - head_r, head[0] + head_r, head[1] + head_r], outline=_COLOURS["centre"],
                 width=2)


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


VIEWS = ("front", "side")
# Yaw (degrees) that turns a body facing +z to each view; the projection's camera looks along -z.
_VIEW_YAW = {"front": 0.0, "side": 90.0}
_VIEW_PITCH = 8.0


def body_aligned(joints: np.ndarray, view: str) -> np.ndarray:
    """Every pose moved onto the origin of the floor and turned about the vertical so that its hips face the
    camera (``front``) or point the body to the picture's right (``side``). Facing is per pose, from the hip
    line (left hip minus right hip, forward = across x up), so a turning walk stays face-on."""
    if view not in _VIEW_YAW:
        raise ValueError(f"view: expected one of {', '.join(VIEWS)}, found {view!r}")
    j = _check(joints)
    j = j - j[:, :1] * np.array([1.0, 0.0, 1.0])
    across = j[:, JOINT_INDEX["L_hip"]] - j[:, JOINT_INDEX["R_hip"]]
    # forward = across x up on the ground plane: (-across_z, 0, across_x)
    heading = np.arctan2(-across[:, 2], across[:, 0])  # atan2(forward_x, forward_z)
    theta = np.radians(_VIEW_YAW[view]) - heading
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    x, z = j[..., 0], j[..., 2]
    return np.stack([c * x + s * z, j[..., 1], -s * x + c * z], axis=-1)


def pose_sheet(joints: np.ndarray, n_frames: int = 4, height: int = 120, views: tuple[str, ...] = VIEWS,
               height_m: float | None = None, view_width: int | None = None) -> Image.Image:
    """``n_frames`` evenly spaced poses, each drawn once per view in ``views`` side by side (body-aligned, see
    :func:`body_aligned`), as one image ``height`` pixels high.

    ``height_m`` fixes the scale: the picture spans that many metres from the floor up (pass the same value to
    every sheet that is compared, so a crouch is visibly lower). Left out, it is the clip's own top plus a margin.
    """
    joints = _check(joints)
    for view in views:
        if view not in _VIEW_YAW:
            raise ValueError(f"views: expected each of {', '.join(VIEWS)}, found {view!r}")
    idx = np.linspace(0, len(joints) - 1, min(n_frames, len(joints))).round().astype(int)
    top = float(joints[..., 1].max()) * 1.08 if height_m is None else float(height_m)
    if not np.isfinite(top) or top <= 0:
        raise ValueError(f"height_m: expected a positive height in metres, found {top}")
    view_width = view_width or int(round(0.6 * height))
    scale = 0.92 * height / top
    floor_px = height - 0.04 * height
    sheet = Image.new("RGB", (view_width * len(views) * len(idx), height), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    aligned = {view: _project(body_aligned(joints[idx], view), yaw_deg=0.0, pitch_deg=_VIEW_PITCH)
               for view in views}
    for k in range(len(idx)):
        for v, view in enumerate(views):
            x0 = (k * len(views) + v) * view_width
            p = aligned[view][k]
            pts = np.empty_like(p)
            pts[:, 0] = x0 + view_width / 2 + p[:, 0] * scale
            pts[:, 1] = floor_px - p[:, 1] * scale
            _draw_pose(draw, pts, floor_px, view_width, x0=x0, bone=2, head_r=4)
        if k:  # a rule between poses; the two views of one pose share a cell
            draw.line([(k * len(views) * view_width, 0), (k * len(views) * view_width, height)], fill=(160, 160, 160))
    return sheet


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
