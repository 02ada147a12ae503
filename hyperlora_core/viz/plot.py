"""A labelled scatter plot as a PNG with Pillow alone (the reports need one plot; no matplotlib)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from PIL import Image, ImageDraw

from ..fileio import save_image


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if hi <= lo:
        hi = lo + 1.0
    return [lo + (hi - lo) * k / (n - 1) for k in range(n)]


def scatter_plot(points: Sequence[tuple[float, float]], labels: Sequence[str], path: str | Path, *,
                 xlabel: str, ylabel: str, title: str = "", connect: bool = True,
                 size: tuple[int, int] = (640, 440)) -> Path:
    """Draw ``points`` (x, y) with a text label each, optionally joined in order (a sweep), with axes and ticks."""
    if len(points) != len(labels):
        raise ValueError(f"scatter_plot: {len(points)} points for {len(labels)} labels")
    w, h = size
    left, right, top, bottom = 70, 20, 36, 50
    img = Image.new("RGB", size, (255, 255, 255))
    d = ImageDraw.Draw(img)
    xs = [p[0] for p in points] or [0.0]
    ys = [p[1] for p in points] or [0.0]
    pad_x = (max(xs) - min(xs)) * 0.08 or 0.5
    pad_y = (max(ys) - min(ys)) * 0.08 or 0.5
    x0, x1, y0, y1 = min(xs) - pad_x, max(xs) + pad_x, min(ys) - pad_y, max(ys) + pad_y

    def to_px(x: float, y: float) -> tuple[float, float]:
        return (left + (x - x0) / (x1 - x0) * (w - left - right), h - bottom - (y - y0) / (y1 - y0) * (h - top - bottom))

    d.rectangle([left, top, w - right, h - bottom], outline=(0, 0, 0))
    for t in _ticks(x0, x1):
        px, _ = to_px(t, y0)
        d.line([px, h - bottom, px, h - bottom + 4], fill=(0, 0, 0))
        d.text((px - 14, h - bottom + 6), f"{t:.3g}", fill=(0, 0, 0))
    for t in _ticks(y0, y1):
        _, py = to_px(x0, t)
        d.line([left - 4, py, left, py], fill=(0, 0, 0))
        d.text((8, py - 6), f"{t:.3g}", fill=(0, 0, 0))
    d.text((w // 2 - 3 * len(xlabel), h - 20), xlabel, fill=(0, 0, 0))
    d.text((8, 12), ylabel, fill=(0, 0, 0))
    if title:
        d.text((w // 2 - 3 * len(title), 12), title, fill=(0, 0, 0))
    px_points = [to_px(x, y) for x, y in points]
    if connect and len(px_points) > 1:
        d.line(px_points, fill=(120, 120, 200), width=2)
    for (px, py), label in zip(px_points, labels):
        d.ellipse([px - 4, py - 4, px + 4, py + 4], fill=(200, 40, 40))
        d.text((px + 6, py - 12), label, fill=(0, 0, 0))
    path = Path(path)
    save_image(img, path)
    return path
