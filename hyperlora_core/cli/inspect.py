"""``hyperlora validate`` / ``hyperlora inspect``: read a dataset or clip library and report on it.

Both read every file with the project's readers (so they check exactly what a job would load) and
print counts plus the :class:`~hyperlora_core.data.ReadReport` summary; ``inspect`` also lists the
first items. With ``--strict`` the first problem stops the read and the exit code is 1.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import typer

from ..data import HumanML3D, ReadReport, Style100, read_clip_library
from ..errors import InputError
from . import app

KINDS = ("humanml3d", "100style", "clips")


def detect_kind(path: str) -> str:
    """Guess the layout: a 100STYLE index wins, then HumanML3D (motions and texts), else a clip library."""
    if "://" in path:
        return "clips"
    root = Path(path)
    if not root.is_dir():
        return "clips"
    if any(root.glob("100STYLE_name_dict*.txt")) or (
            (root / "new_joint_vecs").is_dir() and any(root.glob("*style*.json"))):
        return "100style"
    if (root / "new_joint_vecs").is_dir() and (root / "texts").is_dir():
        return "humanml3d"
    return "clips"


def _read_humanml3d(path: str, strict: bool, split: str | None, show: Callable[[str], None]) -> ReadReport:
    data = HumanML3D(path, split=split, strict=strict)
    entries = captions = segments = 0
    for entry in data:
        entries += 1
        captions += len(entry.captions)
        segments += entry.name != entry.clip_id
        show(f"{entry.name}  {entry.length} frames  {len(entry.captions)} captions  {entry.captions[0].text!r}")
    typer.echo(f"ids: {len(data)}  entries: {entries} ({segments} segments)  captions: {captions}")
    return data.report


def _read_style100(path: str, strict: bool, split: str | None, show: Callable[[str], None]) -> ReadReport:
    data = Style100(path, strict=strict, split=split)
    frames = 0
    for clip in data:
        frames += clip.length
        show(f"{clip.id}  {clip.style} (label {clip.label})  {clip.content}  {clip.length} frames")
    data.unseen_styles()
    typer.echo(f"clips with files: {len(data)}  styles: {len(data.styles())}  frames: {frames}")
    return data.report


def _read_clips(path: str, strict: bool, split: str | None, show: Callable[[str], None]) -> ReadReport:
    library = read_clip_library(path, strict=strict)
    clips = with_joints = frames = 0
    for record in library:
        clips += 1
        frames += record.length
        with_joints += record.joints is not None
        show(f"{record.name}  {record.length} frames  {'joints' if record.joints is not None else ''}  "
             f"{record.source}")
    typer.echo(f"library: {library.kind}  files: {len(library.files())}  clips: {clips} "
               f"(with joints: {with_joints})  frames: {frames}")
    return library.report


_READERS = {"humanml3d": _read_humanml3d, "100style": _read_style100, "clips": _read_clips}


def _run(path: str, kind: str | None, strict: bool, split: str | None, listing: int, problems: int) -> None:
    if kind is not None and kind not in KINDS:
        raise typer.BadParameter(f"expected one of {', '.join(KINDS)}, found {kind!r}", param_hint="--kind")
    kind = kind or detect_kind(path)
    mode = (f" (split {split})" if split else "") + (" [strict]" if strict else "")
    typer.echo(f"{path}: reading as {kind}{mode}")
    shown = [0]

    def show(line: str) -> None:
        if shown[0] < listing:
            typer.echo(f"  {line}")
        shown[0] += 1

    try:
        report = _READERS[kind](path, strict, split, show)
    except InputError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
    typer.echo(report.summary())
    for line in report.details(problems):
        typer.echo(f"  {line}")
    if len(report.skipped) > problems:
        typer.echo(f"  ... and {len(report.skipped) - problems} more")


_PATH = typer.Argument(..., help="dataset root, clip folder, .npy/.parquet file or fsspec URL")
_KIND = typer.Option(None, "--kind", help="humanml3d | 100style | clips (default: detected)")
_STRICT = typer.Option(False, "--strict", help="stop at the first problem, exit code 1")
_SPLIT = typer.Option(None, "--split", help="split to read (HumanML3D train/val/test/all, 100STYLE split)")
_PROBLEMS = typer.Option(10, "--problems", min=0, help="skipped items to print in full")


@app.command()
def validate(path: str = _PATH, kind: str = _KIND, strict: bool = _STRICT, split: str = _SPLIT,
             problems: int = _PROBLEMS) -> None:
    """Read every file of a dataset or clip library and report counts and problems."""
    _run(path, kind, strict, split, 0, problems)


@app.command()
def inspect(path: str = _PATH, kind: str = _KIND, strict: bool = _STRICT, split: str = _SPLIT,
            problems: int = _PROBLEMS,
            items: int = typer.Option(10, "--items", min=0, help="items to list")) -> None:
    """Like ``validate``, and list the first items (name, frames, captions or style)."""
    _run(path, kind, strict, split, items, problems)
