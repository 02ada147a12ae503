"""``hyperlora validate`` / ``hyperlora inspect``: read a dataset or clip library and report on it.

Both read every file with the project's readers (so they check exactly what a job would load) and
print counts plus the :class:`~hyperlora_core.data.ReadReport` summary; ``inspect`` also lists the
first items. With ``--strict`` the first problem stops the read and the exit code is 1. Bad clips
are reported and skipped, as a job would skip them; a HumanML3D folder's missing or malformed
``Mean.npy``/``Std.npy`` makes ``validate`` exit 1 (training and evaluation cannot use the folder),
while ``inspect`` prints it as a problem line (a folder read only for prompts or clips needs neither).

A pipeline output (kind ``run``: a folder with ``shards/``, ``plan.json`` or ``manifest.json``) is
read with :mod:`hyperlora_core.shards.check` instead: ``inspect`` prints its summary (counts,
schema, metric statistics, errors, manifest), ``validate`` checks every shard against the plan and
exits 1 on any problem. URLs are not probed for that layout; pass ``--kind run`` for them.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import typer

from ..data import HumanML3D, ReadReport, Style100, read_clip_library
from ..errors import InputError
from ..shards.check import summarize_output, validate_output
from ..shards.write import MANIFEST_FILE, PLAN_FILE, SHARD_DIR
from . import app

KINDS = ("humanml3d", "100style", "clips", "run")


def detect_kind(path: str) -> str:
    """Guess the layout: a pipeline output, then a 100STYLE index, then HumanML3D (motions and texts),
    else a clip library."""
    if "://" in path:
        return "clips"
    root = Path(path)
    if not root.is_dir():
        return "clips"
    if (root / SHARD_DIR).is_dir() or (root / PLAN_FILE).is_file() or (root / MANIFEST_FILE).is_file():
        return "run"
    if any(root.glob("100STYLE_name_dict*.txt")) or (
            (root / "new_joint_vecs").is_dir() and any(root.glob("*style*.json"))):
        return "100style"
    if (root / "new_joint_vecs").is_dir() and (root / "texts").is_dir():
        return "humanml3d"
    return "clips"


Read = tuple[ReadReport, list[InputError]]  # the report, and problems that make the whole dataset unusable


def _read_humanml3d(path: str, strict: bool, split: str | None, show: Callable[[str], None]) -> Read:
    data = HumanML3D(path, split=split, strict=strict)
    entries = captions = segments = 0
    for entry in data:
        entries += 1
        captions += len(entry.captions)
        segments += entry.name != entry.clip_id
        show(f"{entry.name}  {entry.length} frames  {len(entry.captions)} captions  {entry.captions[0].text!r}")
    typer.echo(f"ids: {len(data)}  entries: {entries} ({segments} segments)  captions: {captions}")
    # Training and the evaluator need Mean/Std; a folder read only for its prompts or clips does not,
    # so inspect reports them as problem lines, validate fails on them (see _run).
    problems = data.statistics_problems()
    if problems and strict:
        raise problems[0]
    for err in problems:
        typer.echo(f"statistics: problem: {err}")
    if not problems:
        mean, std = data.mean_std()
        typer.echo(f"statistics: Mean.npy/Std.npy ({mean.shape[0]},), std {float(std.min()):.4g}..{float(std.max()):.4g}")
    return data.report, problems


def _read_style100(path: str, strict: bool, split: str | None, show: Callable[[str], None]) -> Read:
    data = Style100(path, strict=strict, split=split)
    frames = 0
    for clip in data:
        frames += clip.length
        show(f"{clip.id}  {clip.style} (label {clip.label})  {clip.content}  {clip.length} frames")
    data.unseen_styles()
    typer.echo(f"clips with files: {len(data)}  styles: {len(data.styles())}  frames: {frames}")
    return data.report, []


def _read_clips(path: str, strict: bool, split: str | None, show: Callable[[str], None]) -> Read:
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
    return library.report, []


_READERS = {"humanml3d": _read_humanml3d, "100style": _read_style100, "clips": _read_clips}


def _num(value: Any) -> str:
    return "-" if value is None else f"{value:.4g}"


def _counts(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in counts.items()) or "-"


def _inspect_run(path: str, problems: int) -> None:
    s = summarize_output(path)
    if not s["shards"] and not s["unreadable"] and s["plan"] is None and s["manifest"] is None:
        typer.echo(f"error: {path}: no pipeline output; expected {SHARD_DIR}/, {PLAN_FILE} or {MANIFEST_FILE}",
                   err=True)
        raise typer.Exit(1)
    versions = ", ".join(f"v{v}" if isinstance(v, int) else str(v) for v in s["schema_versions"]) or "-"
    typer.echo(f"shards: {s['shards']}  rows: {s['rows']}  error files: {s['error_shards']}  "
               f"error rows: {s['error_rows']}  schema: {versions}")
    if isinstance(s["plan"], dict):
        typer.echo(f"plan: {s['plan'].get('planned')} clips in {s['plan'].get('shards')} shards")
        skipped = s["plan"].get("skipped_inputs") or []
        if skipped:  # inputs --skip-bad-inputs left out: no clip was planned for them, so no error row names them
            typer.echo(f"skipped inputs: {len(skipped)} (--skip-bad-inputs; not planned, so not in the errors table)")
            for line in skipped[:problems]:
                typer.echo(f"  {line}")
            if len(skipped) > problems:
                typer.echo(f"  ... and {len(skipped) - problems} more")
    if s["unreadable"]:
        typer.echo(f"unreadable: {len(s['unreadable'])} files, e.g. {s['unreadable'][0]} (run validate)")
    typer.echo(f"jobs: {_counts(s['jobs'])}")
    typer.echo(f"styles: {_counts(s['styles'])}")
    f = s["frames"]
    typer.echo(f"frames: mean {_num(f['mean'])}  min {_num(f['min'])}  max {_num(f['max'])}")
    cols = ("count", "mean", "std", "min", "median", "p95", "max")
    typer.echo(f"  {'metric':<20}" + "".join(f"{c:>10}" for c in cols))
    for name, stats in s["metrics"].items():
        typer.echo(f"  {name:<20}{stats['count']:>10}" + "".join(f"{_num(stats[c]):>10}" for c in cols[1:]))
    sr = s.get("style_recognition") or {}
    if sr.get("rows"):
        typer.echo(f"style classifier's top-1 is the reference's style in {100 * sr['top1']:.1f}% of "
                   f"{sr['rows']} rows")
    if s["error_rows"]:
        typer.echo(f"errors by stage: {_counts(s['errors_by_stage'])}")
        for line in s["error_examples"][:problems]:
            typer.echo(f"  {line}")
    m = s["manifest"]
    if isinstance(m, dict):
        typer.echo(f"manifest: job {m.get('job')}  model_hash {m.get('model_hash')}  "
                   f"code_version {m.get('code_version')}  clips/s {_num(m.get('clips_per_s'))}")
        for key in ("counts", "timings"):
            if isinstance(m.get(key), dict):
                typer.echo(f"  {key}: " + ", ".join(f"{k} {v}" for k, v in m[key].items()
                                                   if not isinstance(v, (dict, list))))
    for key in ("plan_error", "manifest_error"):
        if key in s:
            typer.echo(f"  problem: {s[key]}")
    if s["columns"]:
        typer.echo("columns: " + ", ".join(f"{k} {v}" for k, v in s["columns"].items()))


def _validate_run(path: str, problems: int) -> None:
    from ..pipeline.cache import TensorCache

    report = validate_output(path)
    typer.echo(report.summary(limit=problems))
    # The run's own precompute cache (a shared --cache elsewhere is checked by the jobs that read it).
    entries, damaged, older = TensorCache(f"{str(path).rstrip('/')}/cache").check_all()
    if entries:
        typer.echo(f"cache: {entries} entries, {len(damaged)} damaged, {older} from an older version without a "
                   "digest (the next run recomputes both; only damage fails validate)")
        for err in damaged[:problems]:
            typer.echo(f"  problem: {err}")
    if not report.ok or damaged:
        raise typer.Exit(1)


def _run(path: str, kind: str | None, strict: bool, split: str | None, listing: int, problems: int,
         inspecting: bool = False) -> None:
    if kind is not None and kind not in KINDS:
        raise typer.BadParameter(f"expected one of {', '.join(KINDS)}, found {kind!r}", param_hint="--kind")
    kind = kind or detect_kind(path)
    mode = (f" (split {split})" if split else "") + (" [strict]" if strict else "")
    typer.echo(f"{path}: reading as {kind}{mode}")
    if kind == "run":
        try:
            (_inspect_run if inspecting else _validate_run)(path, problems)
        except InputError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(1) from None
        return
    shown = [0]

    def show(line: str) -> None:
        if shown[0] < listing:
            typer.echo(f"  {line}")
        shown[0] += 1

    try:
        report, unusable = _READERS[kind](path, strict, split, show)
    except InputError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
    typer.echo(report.summary())
    for line in report.details(problems):
        typer.echo(f"  {line}")
    if len(report.skipped) > problems:
        typer.echo(f"  ... and {len(report.skipped) - problems} more")
    if unusable and not inspecting:
        files = ", ".join(dict.fromkeys(Path(err.source).name for err in unusable))
        typer.echo(f"error: {path}: not usable for training or evaluation: {len(unusable)} problem(s) with "
                   f"{files} (the 'statistics: problem' lines above)", err=True)
        raise typer.Exit(1)


_PATH = typer.Argument(..., help="dataset root, clip folder, pipeline output, .npy/.parquet file or fsspec URL")
_KIND = typer.Option(None, "--kind", help="humanml3d | 100style | clips | run (default: detected)")
_STRICT = typer.Option(False, "--strict", help="stop at the first problem, exit code 1")
_SPLIT = typer.Option(None, "--split", help="split to read (HumanML3D train/val/test/all, 100STYLE split)")
_PROBLEMS = typer.Option(10, "--problems", min=0, help="skipped items to print in full")


@app.command(epilog="Examples: hyperlora validate out/augment · hyperlora validate /data/HumanML3D --kind humanml3d --split test")
def validate(path: str = _PATH, kind: str = _KIND, strict: bool = _STRICT, split: str = _SPLIT,
             problems: int = _PROBLEMS) -> None:
    """Read every file of a dataset, clip library or pipeline output and report counts and problems.

    Exits 1 on a pipeline output's problems and on a HumanML3D folder without usable Mean.npy/Std.npy;
    bad clips are reported and skipped (exit 1 for them too with --strict)."""
    _run(path, kind, strict, split, 0, problems)


@app.command(epilog="Examples: hyperlora inspect out/augment · hyperlora inspect /data/100STYLE --kind 100style")
def inspect(path: str = _PATH, kind: str = _KIND, strict: bool = _STRICT, split: str = _SPLIT,
            problems: int = _PROBLEMS,
            items: int = typer.Option(10, "--items", min=0, help="items to list")) -> None:
    """Like ``validate``, and list the first items; for a pipeline output, print its summary."""
    _run(path, kind, strict, split, items, problems, inspecting=True)
