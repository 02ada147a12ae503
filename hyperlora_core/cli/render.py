"""``hyperlora render``: stick-figure PNG strip and GIF of a clip file."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from ..arrays import check_features, check_joints, classify_clip_array, load_npy
from ..errors import InputError
from ..motion import features_to_joints
from ..viz import render_gif, render_strip
from . import app


def load_clip_array(path: Path) -> np.ndarray:
    """Joints (T, 22, 3) from a ``.npy`` of joints or of 263-d features (told apart by shape).

    Read with the package's safe loader (never unpickled) and checked like every input: an empty,
    pickled, wrongly shaped or non-finite clip is refused naming the file, never drawn.
    """
    try:
        arr = load_npy(path)
        if classify_clip_array(arr, str(path)) == "features":
            return features_to_joints(check_features(arr, str(path), min_frames=1))
        return check_joints(arr, str(path), min_frames=1)
    except InputError as err:
        raise typer.BadParameter(str(err)) from None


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
