"""``hyperlora render``: stick figures of a clip file, or of a run's clips beside their references.

    hyperlora render clip.npy --gif clip.gif                      # one .npy of joints or features
    hyperlora render clip.npy --view body                         # posture: each pose from the front and the side
    hyperlora render out/augment --sample 4                       # 4 random stylized clips of the run
    hyperlora render out/augment --sample 2 --style Zombie --format mp4
    hyperlora render out/augment --clip 1234567890123             # one clip by id or name
"""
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


VIEWS = ("oblique", "body")


def _render_file(clip: Path, out: Path | None, gif: Path | None, frames: int, view: str = "oblique") -> None:
    from ..fileio import save_image
    from ..viz.render import pose_sheet

    if view not in VIEWS:
        raise typer.BadParameter(f"--view: expected one of {', '.join(VIEWS)}, found {view!r}")
    joints = load_clip_array(clip)
    out = out or clip.with_suffix(".png")
    if view == "body":
        save_image(pose_sheet(joints, n_frames=frames, height=160), out)
        typer.echo(f"wrote {out}")
    else:
        typer.echo(f"wrote {render_strip(joints, out, n_frames=frames)}")
    if gif is not None:
        typer.echo(f"wrote {render_gif(joints, gif)}")


def _render_run(run: str, out: Path | None, clip: str | None, sample: int | None, style: str | None, seed: int,
                fmt: str, poses: int) -> None:
    from ..data import safe_name
    from ..fileio import save_image
    from ..pipeline.previews import comparisons, select_rows
    from ..shards.read import read_output
    from ..viz.compare import ANIMATION_FORMATS, animation_frames, trail_image, write_animation

    if fmt not in ANIMATION_FORMATS:
        raise InputError("--format", "unknown animation format", expected=" or ".join(ANIMATION_FORMATS),
                         found=repr(fmt))
    arrays = read_output(run)
    if len(arrays) == 0:
        raise InputError(run, "no clips to draw", expected="a run with finished shards", found="none")
    rows = select_rows(arrays, run, clip=clip, sample=sample, style=style, seed=seed)
    if out is None:
        if "://" in run:
            raise InputError("--out", "a folder is needed for a run on a URL", expected="a local folder",
                             found="none given")
        out = Path(run) / "renders"
    for c in comparisons(run, arrays, rows, log=lambda line: typer.echo(line, err=True)):
        base = out / safe_name(c.name)
        trail = trail_image(c.panels, poses=poses)
        save_image(trail, base.with_suffix(".png"))
        write_animation(animation_frames(c.panels), base.with_suffix(f".{fmt}"))
        shown = ", ".join(p.label for p in c.panels)
        typer.echo(f"wrote {base}.png and {base}.{fmt} ({shown})")
        for why in c.missing:
            typer.echo(f"  not shown: {why}", err=True)


@app.command(epilog="Examples: hyperlora render out/augment --sample 4 · hyperlora render clip.npy --gif clip.gif")
def render(
    target: str = typer.Argument(..., help="a .npy of joints or 263-d features, or a run's output folder / URL"),
    out: Path = typer.Option(None, help="file mode: the PNG strip (default: next to the clip); "
                                        "run mode: the folder for the pictures (default: OUT/renders)"),
    gif: Path = typer.Option(None, help="file mode: also write an animated GIF here"),
    frames: int = typer.Option(8, min=1, help="file mode: poses in the strip; run mode: poses in each trail"),
    clip: str = typer.Option(None, help="run mode: the clip id or name to draw"),
    sample: int = typer.Option(None, min=1, help="run mode: draw N clips drawn at random (stylized rows)"),
    style: str = typer.Option(None, help="run mode, with --sample: only clips of this style label"),
    seed: int = typer.Option(0, help="run mode: seed of the --sample draw"),
    fmt: str = typer.Option("gif", "--format", help="run mode: animation as gif or mp4"),
    view: str = typer.Option("oblique", help="file mode: 'oblique' (a camera fixed in the world, framed on the whole "
                                             "clip: shows the travel) or 'body' (every pose turned to face the "
                                             "camera and again to walk right, on one scale in metres: shows "
                                             "posture, a lean or a wide stance whichever way the clip walks)"),
) -> None:
    """Draw clips as stick figures.

    A clip file gives a PNG strip (and a GIF with --gif). A run's output gives, per chosen clip, a PNG of
    trails (poses over time, brightening from the first frame to the last) and an animation, with the
    generated clip beside its style reference, its source (transfer) and the same-seed unstylized clip
    when the run has one.
    """
    path = Path(target)
    if path.is_file():
        if clip is not None or sample is not None:
            raise typer.BadParameter(f"{target}: --clip and --sample draw clips of a run's output folder, "
                                     f"not of a single .npy file")
        _render_file(path, out, gif, frames, view)
        return
    if "://" not in target and not path.exists():
        raise typer.BadParameter(f"{target}: no such file or folder (expected a .npy clip or a run's output)")
    try:
        _render_run(target, out, clip, sample, style, seed, fmt, max(frames, 2))
    except InputError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
