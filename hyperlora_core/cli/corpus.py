"""``hyperlora corpus``: write the embedded procedural HumanML3D + 100STYLE corpus, print a summary."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from ..errors import InputError
from ..fileio import read_json
from ..shards.write import check_writable
from ..data.corpus import DEFAULT_CLIPS, DEFAULT_STYLE_CLIPS, content_plan, write_corpus
from ..data.corpus.writer import CorpusSummary
from ..motion import features_to_joints
from ..viz import render_strip
from . import app


def render_examples(out: Path, count: int) -> list[Path]:
    """PNG strips of the first ``count`` content clips and the first ``count`` style clips under ``out/renders``."""
    renders = out / "renders"
    written = []
    hml = out / "humanml3d"
    seed = read_json(out / "corpus.json", what="a corpus.json written by hyperlora corpus", missing_ok=False)["seed"]
    originals = [cid for cid in (hml / "all.txt").read_text().split() if not cid.startswith("M")]
    for cid in originals[:count]:
        action = content_plan(seed, int(cid))[0]
        joints = np.load(hml / "new_joints" / f"{cid}.npy")
        written.append(render_strip(joints, renders / f"humanml3d_{cid}_{action}.png"))
    style = out / "100style"
    names = style / "100STYLE_name_dict_Filter.txt"
    lines = names.read_text().splitlines() if names.exists() else []
    # One clip per style first (ids are grouped by style), so a few renders show different styles.
    by_style: dict[str, list[tuple[str, str]]] = {}
    for line in lines:
        sid, bvh, _ = line.split()
        by_style.setdefault(bvh.split("_")[0], []).append((sid, bvh[:-4]))
    picks = [clips[0] for clips in by_style.values()][:count]
    for sid, stem in picks:
        joints = features_to_joints(np.load(style / "new_joint_vecs" / f"{sid}.npy"))
        written.append(render_strip(joints, renders / f"100style_{sid}_{stem}.png"))
    return written


def _describe(summary: CorpusSummary) -> str:
    rate = summary.frames / max(summary.seconds, 1e-9)
    if summary.reused:  # already complete (or finished first by a writer running beside this one)
        head = (f"{summary.out_dir} already holds this corpus: {summary.n_clips} content clips "
                f"(+{summary.n_mirrored} mirrored) and {summary.n_style_clips} style clips, left as it is "
                "(remove the folder to write it again)")
    else:
        head = (f"wrote {summary.n_clips} content clips (+{summary.n_mirrored} mirrored) and "
                f"{summary.n_style_clips} style clips to {summary.out_dir} in {summary.seconds:.1f} s "
                f"({summary.frames} frames, {rate:.0f} frames/s)")
    lines = [
        head,
        "  splits: " + ", ".join(f"{k} {v}" for k, v in summary.splits.items()),
        f"  actions: {len(summary.actions)} ({', '.join(summary.actions)})",
        f"  styles: {len([s for s, n in summary.styles.items() if n])} with clips of {len(summary.styles)}",
        f"  HumanML3D layout: {Path(summary.out_dir) / 'humanml3d'}",
        f"  100STYLE layout:  {Path(summary.out_dir) / '100style'}",
    ]
    return "\n".join(lines)


@app.command(epilog="Example: hyperlora corpus --out out/corpus  (then hyperlora validate out/corpus/humanml3d)")
def corpus(
    out: Path = typer.Option(..., "--out", help="folder to write (created; it must be missing or empty, or hold "
                                                "this corpus already, which is then left as it is)"),
    clips: int = typer.Option(DEFAULT_CLIPS, "--clips", min=1, help="content clips (HumanML3D layout)"),
    style_clips: int = typer.Option(DEFAULT_STYLE_CLIPS, "--style-clips", min=0, help="style clips (100STYLE layout)"),
    seed: int = typer.Option(0, "--seed", min=0, help="corpus seed; the same seed writes the same bytes"),
    render: int = typer.Option(0, "--render", min=0, help="also draw K content and K style clips into OUT/renders"),
    workers: int = typer.Option(None, "--workers", min=1, help="processes (default: one per CPU for big corpora)"),
    as_json: bool = typer.Option(False, "--json", help="print the summary as JSON"),
) -> None:
    """Write the embedded procedural motion corpus (HumanML3D + 100STYLE layouts)."""
    try:
        check_writable(str(out))  # a file or read-only folder fails here, in one line, before any work
        summary = write_corpus(out, clips, style_clips, seed, workers=workers)
    except InputError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    except OSError as err:  # e.g. the disk filling up midway
        typer.echo(f"error: {out}: cannot write the corpus ({type(err).__name__}: {err})", err=True)
        raise typer.Exit(2) from None
    typer.echo(json.dumps(summary.to_dict(), indent=1) if as_json else _describe(summary))
    if render:
        for path in render_examples(out, render):
            typer.echo(f"  rendered {path}")
