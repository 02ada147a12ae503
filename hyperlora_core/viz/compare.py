"""Clips side by side, the way the paper's figures show them (docs/design.md §5, Outputs).

Two pictures per comparison:

* a **trail** per clip: poses every few frames drawn over one another along the path the body walks,
  their colour brightening with time (dark = first frame, light = last), so direction and posture
  read at a glance;
* an **animation**: every clip in its own labelled panel, played together frame by frame (GIF with
  Pillow, MP4 with imageio's ffmpeg), the camera following each body over the floor. Shorter clips
  hold their last pose until the longest ends.

All panels of one comparison share a scale, so a crouch is visibly lower than the reference's stance.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ..fileio import atomic_write, save_image
from ..motion.skeleton import FPS, NUM_JOINTS, PARENTS
from .render import _LEFT, _RIGHT, _check, _project

ANIMATION_FORMATS = ("gif", "mp4")
_LABEL_H = 18
_BG = (255, 255, 255)
# Start and end colour of each side's bones: the trail brightens from the first colour to the second.
_SIDE_RAMPS = {"left": ((120, 20, 20), (250, 170, 160)), "right": ((15, 40, 110), (150, 190, 250)),
               "centre": ((20, 20, 20), (185, 185, 185))}


@dataclass(frozen=True)
class Panel:
    """One clip to show: its label (drawn above it) and joints ``(T, 22, 3)`` in metres."""

    label: str
    joints: np.ndarray


def _side(child: int) -> str:
    return "left" if child in _LEFT else "right" if child in _RIGHT else "centre"


def _ramp(side: str, u: float) -> tuple[int, int, int]:
    lo, hi = _SIDE_RAMPS[side]
    return tuple(int(round(a + (b - a) * u)) for a, b in zip(lo, hi))


class _Camera:
    """The oblique view of render.py, framed on every panel's projected joints at once."""

    def __init__(self, clips: list[np.ndarray], size: int, centre_each: bool):
        self.size = size
        self.centre_each = centre_each
        projected = [_project(self._place(j)) for j in clips]
        floor = _project(np.zeros((1, 1, 3)))[0, 0, 1]
        lo = np.min([p.reshape(-1, 2).min(0) for p in projected], axis=0)
        hi = np.max([p.reshape(-1, 2).max(0) for p in projected], axis=0)
        lo[1] = min(lo[1], floor)
        if centre_each:
            span = np.max([np.ptp(p.reshape(-1, 2), axis=0) for p in projected], axis=0)
            span[1] = max(span[1], hi[1] - lo[1])
        else:
            span = hi - lo
        self.scale = 0.85 * size / max(float(span.max()), 1e-6)
        self.floor = floor
        self.lo, self.hi = lo, hi

    def _place(self, joints: np.ndarray) -> np.ndarray:
        # Each clip starts on its own spot: panels compare posture and path, not where the sampler began.
        return joints - joints[:1, :1] * np.array([1.0, 0.0, 1.0])

    def pixels(self, joints: np.ndarray) -> tuple[np.ndarray, float]:
        """Pixel coordinates ``(T, 22, 2)`` of a clip and the floor line's y."""
        p = _project(self._place(joints))
        if self.centre_each:
            flat = p.reshape(-1, 2)
            centre = np.array([(flat[:, 0].min() + flat[:, 0].max()) / 2, (self.lo[1] + self.hi[1]) / 2])
        else:
            centre = (self.lo + self.hi) / 2
        px = np.empty_like(p)
        px[..., 0] = self.size / 2 + (p[..., 0] - centre[0]) * self.scale
        px[..., 1] = self.size / 2 - (p[..., 1] - centre[1]) * self.scale
        return px, self.size / 2 - (self.floor - centre[1]) * self.scale


def _bones(draw: ImageDraw.ImageDraw, pts: np.ndarray, u: float, width: int) -> None:
    for child in range(1, NUM_JOINTS):
        draw.line([tuple(pts[PARENTS[child]]), tuple(pts[child])], fill=_ramp(_side(child), u), width=width)
    head = pts[15]
    draw.ellipse([head[0] - 4, head[1] - 4, head[0] + 4, head[1] + 4], outline=_ramp("centre", u), width=2)


def _labelled(img: Image.Image, label: str) -> Image.Image:
    out = Image.new("RGB", (img.width, img.height + _LABEL_H), _BG)
    out.paste(img, (0, _LABEL_H))
    ImageDraw.Draw(out).text((4, 3), label[: max(1, img.width // 6)], fill=(0, 0, 0))
    return out


def _check_panels(panels: list[Panel]) -> list[np.ndarray]:
    if not panels:
        raise ValueError("panels: expected at least one clip to draw, found none")
    return [_check(p.joints) for p in panels]


def trail_image(panels: list[Panel], poses: int = 10, size: int = 320) -> Image.Image:
    """One labelled trail per clip, side by side: ``poses`` poses each, dark (start) to light (end)."""
    clips = _check_panels(panels)
    cam = _Camera(clips, size, centre_each=True)
    tiles = []
    for panel, joints in zip(panels, clips):
        px, floor = cam.pixels(joints)
        img = Image.new("RGB", (size, size), _BG)
        draw = ImageDraw.Draw(img)
        draw.line([(0, floor), (size, floor)], fill=(200, 200, 200), width=1)
        idx = np.linspace(0, len(joints) - 1, min(poses, len(joints))).round().astype(int)
        # Later poses are drawn last, on top: the end of the motion is what the eye follows.
        for k, i in enumerate(idx):
            _bones(draw, px[i], k / max(len(idx) - 1, 1), width=2)
        tiles.append(_labelled(img, panel.label))
    out = Image.new("RGB", (size * len(tiles), tiles[0].height), _BG)
    for k, tile in enumerate(tiles):
        out.paste(tile, (k * size, 0))
    return out


def animation_frames(panels: list[Panel], size: int = 240, every: int = 1) -> list[Image.Image]:
    """Frames of all clips played together, each in its own labelled panel (every ``every``-th frame)."""
    clips = _check_panels(panels)
    if every < 1:
        raise ValueError(f"every: expected a positive frame step, found {every!r}")
    # The camera follows each body over the floor so figures fill their panel; the trail shows the path.
    clips = [j - j[:, :1] * np.array([1.0, 0.0, 1.0]) for j in clips]
    cam = _Camera(clips, size, centre_each=False)
    pixels = [cam.pixels(j) for j in clips]
    length = max(len(j) for j in clips)
    frames = []
    for t in range(0, length, every):
        canvas = Image.new("RGB", (size * len(clips), size + _LABEL_H), _BG)
        draw = ImageDraw.Draw(canvas)
        for k, (panel, (px, floor)) in enumerate(zip(panels, pixels)):
            i = min(t, len(px) - 1)
            pts = px[i] + np.array([k * size, _LABEL_H])
            draw.line([(k * size, floor + _LABEL_H), ((k + 1) * size, floor + _LABEL_H)], fill=(200, 200, 200))
            _bones(draw, pts, 0.0, width=3)
            draw.text((k * size + 4, 3), panel.label[: max(1, size // 6)], fill=(0, 0, 0))
            if k:
                draw.line([(k * size, 0), (k * size, size + _LABEL_H)], fill=(225, 225, 225))
        frames.append(canvas)
    return frames


def write_animation(frames: list[Image.Image], path: str | Path, fps: float = FPS) -> Path:
    """Write ``frames`` as a GIF or an MP4 (by the suffix of ``path``); returns the path."""
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ANIMATION_FORMATS:
        raise ValueError(f"{path}: expected a .gif or .mp4 file name, found suffix {path.suffix!r}")
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    if kind == "gif":
        save_image(frames[0], path, save_all=True, append_images=frames[1:], duration=int(round(1000 / fps)), loop=0)
        return path
    import imageio.v3 as iio

    # H.264 wants even sides; pad with background rather than scale (no resampling blur).
    w, h = frames[0].size
    W, H = w + w % 2, h + h % 2
    stack = np.zeros((len(frames), H, W, 3), dtype=np.uint8)
    stack[:] = _BG
    for k, f in enumerate(frames):
        stack[k, :h, :w] = np.asarray(f.convert("RGB"))
    # imageio-ffmpeg writes yuv420p by default: what browsers and players decode.
    data = iio.imwrite("<bytes>", stack, extension=".mp4", fps=fps, codec="libx264", macro_block_size=1)
    atomic_write(path, data)
    return path
