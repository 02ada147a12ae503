"""``hyperlora render``: stick-figure PNG strip and GIF of a clip file."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from ..motion import features_to_joints
from ..motion.skeleton import FEATURE_DIM, NUM_JOINTS
from ..viz import render_gif, render_strip
from . import app


def load_clip_array(path: Path) -> np.ndarray:
    """Joints (T, 22, 3) from a ``.npy`` of joints or of 263-d features (told apart by shape)."""
    arr = np.load(path, allow_pickle=False)
    if arr.ndim == 3 and arr.shape[1:] == (NUM_JOINTS, 3):
        return arr
    if arr.ndim == 2 and arr.shape[1] == FEATURE_DIM:
        return features_to_joints(arr)
    raise typer.BadParameter(
        f"{path}: expected joints (T, {NUM_JOINTS}, 3) or features (T, {FEATURE_DIM}), found shape {arr.shape}"
    )


@app.command()
def render(
    clip: Path = typer.Argument(..., exists=True, dir_okay=False, help="a .npy of joints or 263-d features"),
    out: Path = typer.Option(None, help="PNG strip to write (default: next to the clip)"),
    gif: Path = typer.Option(None, help="also write an animated GIF here"),
    frames: int = typer.Option(8, min=1, help="poses in the strip"),
) -> None:
    """Draw a clip as a stick figure."""
    joints = load_clip_array(clip)
    out = out or clip.with_suffix(".png")
    typer.echo(f"wrote {render_strip(joints, out, n_frames=frames)}")
    if gif is not None:
        typer.echo(f"wrote {render_gif(joints, gif)}")
