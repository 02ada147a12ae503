"""The layouts a job's inputs come in, each read into plain records: one reader per format.

* prompts (:class:`PromptRecord`): HumanML3D captions (:func:`humanml3d_prompts`) and text files of
  prompts, one per line (:func:`text_prompts`);
* clips (:class:`LibraryClip`): 100STYLE, the first clip of each style (:func:`style100_clips`), a
  local HumanML3D directory (:func:`humanml3d_clips`) and any other clip library
  (:func:`library_clips`); a bad file or row is yielded, as its ``InputError``, where it was met;
* locators: :func:`read_npy` and :func:`read_parquet_row` read back the clip an ``npy:`` or
  ``parquet:`` locator (:data:`NPY`, :data:`PARQUET`, :data:`ROW_SEP`) names.

:mod:`~hyperlora_core.pipeline.sources` turns these records into a job's inputs (unique ids, limits,
bad inputs collected) and is the module to call; this one knows nothing of it. Numpy only.
"""
from __future__ import annotations

import codecs
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..arrays import (PROBLEM_MISSING, PROBLEM_UNREADABLE, check_features, check_joints, classify_clip_array,
                           load_npy)
from ..data.clips import read_clip_library
from ..data.humanml3d import HumanML3D, parse_caption_line
from ..data.report import ReadReport, Skipped
from ..data.style100 import Style100, content_caption
from ..errors import InputError
from ..motion import joints_to_features
from ..motion.skeleton import FEATURE_DIM, MAX_FRAMES, MIN_FRAMES

__all__ = ["PromptRecord", "LibraryClip", "humanml3d_prompts", "text_prompts", "is_style100", "style100_clips",
           "humanml3d_clips", "library_clips", "read_npy", "read_parquet_row", "source_label", "is_local",
           "NPY", "PARQUET", "ROW_SEP", "Log"]

NPY, PARQUET = "npy", "parquet"
ROW_SEP = "::"  # parquet:<path or URL>::<row>

Log = Callable[[str], None]


@dataclass(frozen=True)
class PromptRecord:
    """One prompt as a reader gives it (the fields of a ``sources.Prompt``)."""

    id: str
    text: str
    frames: int | None
    origin: str


@dataclass
class LibraryClip:
    """One clip as a library gives it, before it becomes a StyleRef or a SourceClip."""

    name: str
    features: np.ndarray
    caption: str | None
    label: str | None
    locator: str
    origin: str


# ---------------------------------------------------------------------------------------------- shared

def source_label(spec: object, split: str | None) -> str:
    """How errors and logs name a source: ``spec``, with its split where one is given."""
    return f"{spec} (split {split})" if split is not None else str(spec)


def _log_report(report: ReadReport, label: str, log: Log) -> None:
    """One log line for what a reader noticed (missing ids, notes); silent when there is nothing."""
    if report.missing or report.notes:
        parts = []
        if report.missing:
            parts.append(f"{len(report.missing)} listed ids have no file (e.g. {report.missing[0]})")
        parts.extend(report.notes)
        log(f"{label}: " + "; ".join(parts))


def _as_error(skipped: Skipped) -> InputError:
    """A reader's recorded problem as the ``InputError`` it was (the message is kept word for word)."""
    return InputError(skipped.source, skipped.reason.removeprefix(f"{skipped.source}: "))


def _drain(report: ReadReport, done: int) -> tuple[list[InputError], int]:
    """The problems a reader recorded since the first ``done`` ones, and the new count."""
    new = report.skipped[done:]
    return [_as_error(s) for s in new], done + len(new)


def is_local(fs: fsspec.AbstractFileSystem) -> bool:
    """Whether ``fs`` is the local file system."""
    proto = fs.protocol
    return "file" in ((proto,) if isinstance(proto, str) else tuple(proto))


def _first_caption(fs: fsspec.AbstractFileSystem, path: str) -> str | None:
    """The first whole-clip caption of a HumanML3D ``texts/<id>.txt`` (else its first caption), or None.

    A missing or malformed caption file leaves a source without a caption (the clip itself is fine).
    """
    try:
        raw = fs.cat_file(path)
        lines = [line for line in raw.decode("utf-8-sig").splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError):
        return None
    captions = []
    for lineno, line in enumerate(lines, 1):
        try:
            captions.append(parse_caption_line(line, path, lineno))
        except InputError:
            continue
    whole = [c for c in captions if c.whole_clip]
    return (whole or captions)[0].text if captions else None


# ---------------------------------------------------------------------------------------------- prompts

def humanml3d_prompts(root: Path, split: str | None, limit: int | None, log: Log) -> list[PromptRecord]:
    """One prompt per caption of every entry of a HumanML3D directory, the first ``limit`` of them.

    ``id = "<entry>#<k>"``, ``frames`` = the entry's length capped at 196; no prompt at all is an error.
    """
    ds = HumanML3D(root, split=split)
    _log_report(ds.report, f"prompts from {source_label(root, split)}", log)
    prompts: list[PromptRecord] = []
    for entry in ds:
        texts = root / "texts" / f"{entry.clip_id}.txt"
        frames = min(entry.length, MAX_FRAMES)
        for k, caption in enumerate(entry.captions):
            prompts.append(PromptRecord(f"{entry.name}#{k}", caption.text, frames, f"{texts}, caption {k}"))
        if limit is not None and len(prompts) >= limit:
            break
    if ds.report.skipped:
        log(f"prompts from {source_label(root, split)}: {len(ds.report.skipped)} files skipped "
            f"({', '.join(f'{kind}: {n}' for kind, n in ds.report.counts().items())}); "
            f"first: {ds.report.skipped[0].reason}")
    if not prompts:
        raise InputError(source_label(root, split), "no prompts", expected="at least one captioned clip",
                         found=ds.report.summary().replace("\n", "; "))
    return prompts[:limit]


def text_prompts(fs: fsspec.AbstractFileSystem, path: str, shown: str, limit: int | None) -> list[PromptRecord]:
    """One prompt per line of a text file (``#`` comments and blank lines skipped), the first ``limit``."""
    try:
        raw = fs.cat_file(path)
    except OSError as exc:
        raise InputError(shown, PROBLEM_UNREADABLE, found=str(exc)) from None
    raw = raw.removeprefix(codecs.BOM_UTF8)  # an editor's BOM is not a problem
    try:
        content = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        lineno = raw[:exc.start].count(b"\n") + 1
        raise InputError(shown, "prompt file is not UTF-8", field=f"line {lineno}", expected="UTF-8 text",
                         found=f"byte 0x{raw[exc.start]:02x} at offset {exc.start}") from None
    prompts: list[PromptRecord] = []
    # split("\n"), not splitlines(): line numbers must match what an editor shows.
    for lineno, line in enumerate(content.split("\n"), 1):
        line = line.rstrip("\r")
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        text, frames = _prompt_line(line, shown, lineno)
        prompts.append(PromptRecord(f"line{lineno:06d}", text, frames, f"{shown}:{lineno}"))
        if limit is not None and len(prompts) >= limit:
            break
    if not prompts:
        raise InputError(shown, "no prompts", expected="one prompt per line, optionally '<TAB><frames>'",
                         found="only blank or '#' lines")
    return prompts


def _prompt_line(line: str, source: str, lineno: int) -> tuple[str, int | None]:
    """``"a man walks\\t120"`` -> ``("a man walks", 120)``; no tab -> frames None."""
    text, _, suffix = line.rpartition("\t") if "\t" in line else (line, "", "")
    frames = None
    if suffix.strip():
        word = suffix.strip()
        if not (word.isdigit() and MIN_FRAMES <= int(word) <= MAX_FRAMES):
            raise InputError(source, "bad frames suffix", field=f"line {lineno}",
                             expected=f"'<prompt><TAB><frames>' with frames an integer in [{MIN_FRAMES}, {MAX_FRAMES}]",
                             found=repr(suffix))
        frames = int(word)
    text = text.strip()
    if not text:
        raise InputError(source, "empty prompt", field=f"line {lineno}", expected="text before the tab",
                         found=repr(line))
    return text, frames


# ---------------------------------------------------------------------------------------------- clips

def is_style100(path: Path) -> bool:
    """Whether ``path`` is a 100STYLE directory (SMooDi layout)."""
    return (path / "new_joint_vecs").is_dir() and (
        any(path.glob("100STYLE_name_dict*.txt")) or any(p for p in path.glob("*.json") if "style" in p.name.lower()))


def style100_clips(root: Path, split: str | None, min_frames: int, log: Log) -> Iterator[LibraryClip | InputError]:
    """The first clip on disk of each 100STYLE style, in the dataset's style order, ``label`` = the style,
    ``caption`` = its content code's caption (100STYLE has no texts; the reference fit reads it).

    Styles without a clip on disk are logged and left out.
    """
    ds = Style100(root, split=split, min_frames=min_frames)
    _log_report(ds.report, f"styles from {source_label(root, split)}", log)
    firsts = {style: ids[0] for style in ds.styles() if (ids := ds.ids_for_style(style))}
    absent = [style for style in ds.styles() if style not in firsts]
    if absent:
        log(f"styles from {source_label(root, split)}: {len(absent)} of {len(ds.styles())} styles have no clip "
            f"on disk and are left out (e.g. {absent[0]})")
    for style, clip_id in firsts.items():
        try:
            clip = ds.get(clip_id)
        except InputError as err:
            yield err
            continue
        yield LibraryClip(clip.id, clip.features, content_caption(clip.content), style,
                          f"{NPY}:{os.path.abspath(clip.source_path)}", clip.source_path)


def library_clips(spec: str, split: str | None, min_frames: int, log: Log) -> Iterator[LibraryClip | InputError]:
    """The clips of any library, in order, with each bad file or row yielded (as an error) where it was met.

    A local HumanML3D directory is read with the HumanML3D reader (splits work, captions are read);
    anything else goes through :func:`~hyperlora_core.data.read_clip_library`, which has no splits.
    """
    fs, path = fsspec.core.url_to_fs(str(spec))
    if is_local(fs) and (Path(path) / "new_joint_vecs").is_dir():
        yield from humanml3d_clips(Path(path), split, min_frames, log)
        return
    if split is not None:
        raise InputError(str(spec), "this clip library has no splits", field="split",
                         expected="null (splits need a local HumanML3D directory)", found=repr(split))
    lib = read_clip_library(spec, min_frames=min_frames)
    _log_report(lib.report, f"clips from {spec}", log)
    done = 0
    for rec in lib:
        errors, done = _drain(lib.report, done)
        yield from errors
        if lib.kind == PARQUET:
            file, _, row = rec.source.rpartition(", row ")
            locator = f"{PARQUET}:{file}{ROW_SEP}{row}"
        else:
            locator = f"{NPY}:{rec.source}"
        caption = rec.meta.get("prompt")
        if lib.kind == "humanml3d":
            caption = _first_caption(lib.fs, f"{lib.path}/texts/{rec.name}.txt")
        label = rec.meta.get("style_label") or rec.meta.get("style")
        yield LibraryClip(rec.name, rec.features, caption, label, locator, rec.source)
    errors, done = _drain(lib.report, done)
    yield from errors


# Longer HumanML3D-layout clips are still good inputs: they are cut to 196 frames, not rejected.
_NO_MAX = sys.maxsize


def humanml3d_clips(root: Path, split: str | None, min_frames: int, log: Log) -> Iterator[LibraryClip | InputError]:
    """Every whole clip of a local HumanML3D directory, caption = its first whole-clip caption."""
    root = Path(os.path.abspath(root))
    ds = HumanML3D(root, split=split, min_frames=min_frames, max_frames=_NO_MAX, texts=False)
    _log_report(ds.report, f"clips from {source_label(root, split)}", log)
    fs = fsspec.filesystem("file")
    done = 0
    for entry in ds:
        errors, done = _drain(ds.report, done)
        yield from errors
        caption = _first_caption(fs, str(root / "texts" / f"{entry.clip_id}.txt"))
        yield LibraryClip(entry.name, entry.features, caption, None, f"{NPY}:{entry.source_path}", entry.source_path)
    errors, done = _drain(ds.report, done)
    yield from errors


# ---------------------------------------------------------------------------------------------- locators

def read_npy(url: str) -> np.ndarray:
    """The features of one ``.npy`` file of features ``(T, 263)`` or joints ``(T, 22, 3)`` (converted)."""
    fs, path = fsspec.core.url_to_fs(url)
    try:
        with fs.open(path, "rb") as f:
            arr = load_npy(f, source=url)
    except FileNotFoundError:
        raise InputError(url, PROBLEM_MISSING, expected="the source clip read when the job was planned") from None
    if classify_clip_array(arr, url) == "features":
        return check_features(arr, url, min_frames=1)
    joints = check_joints(arr, url, min_frames=2)
    try:
        return check_features(joints_to_features(joints), url, min_frames=1)
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(url, "joints could not be converted", found=str(exc)) from None


def read_parquet_row(locator: str, rest: str) -> np.ndarray:
    """The features of the clip shard row that ``rest`` (``<path or URL>::<row>``, the part of ``locator``
    after ``parquet:``) names."""
    url, sep, row_text = rest.rpartition(ROW_SEP)
    if not sep or not row_text.isdigit():
        raise InputError(repr(locator), "bad source locator", expected=f"'{PARQUET}:<path>{ROW_SEP}<row>'",
                         found=repr(locator))
    row = int(row_text)
    where = f"{url}, row {row}"
    fs, path = fsspec.core.url_to_fs(url)
    try:
        with fs.open(path, "rb") as f:
            pf = pq.ParquetFile(f, page_checksum_verification=True)
            if row >= pf.metadata.num_rows:
                raise InputError(where, "no such row", expected=f"a row below {pf.metadata.num_rows}",
                                 found=str(row))
            # Read only the row group that holds the row: a shard can hold many clips.
            start = 0
            for group in range(pf.num_row_groups):
                n = pf.metadata.row_group(group).num_rows
                if row < start + n:
                    break
                start += n
            table = pf.read_row_group(group, columns=["length", "features"])
    except FileNotFoundError:
        raise InputError(url, PROBLEM_MISSING, expected="the shard read when the job was planned") from None
    except (pa.ArrowException, OSError, KeyError) as exc:
        raise InputError(url, PROBLEM_UNREADABLE, expected="a clip shard with length and features columns",
                         found=str(exc)) from None
    length, values = table.column("length")[row - start], table.column("features")[row - start]
    if not length.is_valid or not values.is_valid:
        raise InputError(where, "null value", expected="length and features", found="null")
    n = length.as_py()
    flat = values.values.to_numpy(zero_copy_only=False)
    if n < 1 or flat.size != n * FEATURE_DIM:
        raise InputError(where, "length mismatch", expected=f"length*{FEATURE_DIM} values", found=f"{flat.size}")
    return check_features(flat.reshape(n, FEATURE_DIM), where, min_frames=1)
