"""A job's inputs: text prompts, style references and source clips, read and validated before anything runs.

Three loaders, one per input kind, each taking the ``spec`` a config gives (``"embedded"``, a dataset
directory, a file or an fsspec URL):

* :func:`load_prompts` — HumanML3D captions, or a text file of prompts;
* :func:`load_styles` — 100STYLE (one reference per style), or any clip library (one per clip);
* :func:`load_sources` — a clip library to restyle; only a :class:`SourceClip` *locator* is kept per
  clip, and :func:`read_source_features` reads the clip again where it is needed (a worker), so a
  library of 29k clips never sits in the driver's memory.

Bad style references and sources are collected, not dropped silently: with ``skip_bad=False`` one
:class:`BadInputsError` lists them all before anything starts; with ``skip_bad=True`` they come back
as the second element, to be recorded in the manifest. ``"embedded"`` means the procedural corpus
under ``corpus``, written first when it is missing. Numpy only: this module runs in the driver.

Locators (strings, so a plan can ship them to workers):

* ``npy:<path or URL>`` — one ``.npy`` file of features ``(T, 263)`` or joints ``(T, 22, 3)``
  (joints are converted); HumanML3D clips are ``npy:<root>/new_joint_vecs/<id>.npy``;
* ``parquet:<path or URL>::<row>`` — row ``<row>`` (0-based, over the whole file) of a clip shard;
  the row number follows the *last* ``::``, since fsspec chained URLs contain ``::`` themselves.

Local paths in locators are absolute, so a worker with another working directory reads the same file.
"""
from __future__ import annotations

import codecs
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence, TypeVar

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..data.arrays import (PROBLEM_MISSING, PROBLEM_UNREADABLE, check_features, check_joints, classify_clip_array,
                           load_npy, safe_name)
from ..data.clips import read_clip_library
from ..data.corpus import write_corpus
from ..data.humanml3d import HumanML3D, parse_caption_line
from ..data.report import ReadReport, Skipped
from ..data.style100 import Style100
from ..errors import InputError
from ..motion import joints_to_features
from ..motion.skeleton import FEATURE_DIM, MAX_FRAMES, MIN_FRAMES

__all__ = ["Prompt", "StyleRef", "SourceClip", "BadInputsError", "load_prompts", "load_styles", "load_sources",
           "read_source_features", "ensure_corpus", "EMBEDDED", "DEFAULT_EMBEDDED_SPLIT"]

EMBEDDED = "embedded"
DEFAULT_EMBEDDED_SPLIT = "test"  # "embedded" prompts and sources come from the corpus's test split
NPY, PARQUET = "npy", "parquet"
_ROW_SEP = "::"

Log = Callable[[str], None]


@dataclass(frozen=True)
class Prompt:
    """One text prompt.

    ``id`` is unique in the set but not a file name (``<entry>#<k>`` contains ``#``): pass it through
    :func:`~hyperlora_core.data.safe_name` where it becomes one. ``frames`` is the length of the
    clip the caption describes (at most 196), ``None`` when the source gives none. ``origin`` is the
    file (and caption or line) it came from.
    """

    id: str
    text: str
    frames: int | None
    origin: str


@dataclass(frozen=True, eq=False)
class StyleRef:
    """One style reference: float32 ``(T, 263)`` features (T <= 196, read-only), a file-safe ``id``,
    the style name as ``label`` where the source knows it, and the ``origin`` file."""

    id: str
    label: str | None
    features: np.ndarray
    origin: str


@dataclass(frozen=True)
class SourceClip:
    """One clip to restyle: a file-safe ``id``, its ``caption`` where known, its length in frames (at
    most 196) and the ``locator`` that :func:`read_source_features` reads it back with."""

    id: str
    caption: str | None
    frames: int
    locator: str


class BadInputsError(InputError):
    """Several inputs were bad; ``errors`` holds each one's own :class:`InputError`."""

    def __init__(self, source: str, what: str, errors: Sequence[InputError]):
        self.errors = list(errors)
        listing = "".join(f"\n  - {err}" for err in self.errors)
        super().__init__(source, f"{len(self.errors)} bad {what}(s) (set skip_bad_inputs to record and "
                                 f"skip them):{listing}")


Item = TypeVar("Item", Prompt, StyleRef, SourceClip)


# ---------------------------------------------------------------------------------------------- shared

def ensure_corpus(corpus: str | os.PathLike[str], part: str, log: Log = print) -> Path:
    """``corpus/part`` (``humanml3d`` or ``100style``), writing the embedded corpus first when it is missing."""
    root = Path(corpus)
    if not (root / part).is_dir():
        log(f"writing the embedded corpus to {root} (it has no {part}/ yet)")
        write_corpus(root)
    return root / part


def _check_limit(limit: int | None, name: str) -> None:
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise InputError(name, "bad limit", expected="a positive integer or None", found=repr(limit))


def _where(spec: object, split: str | None) -> str:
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


def _origin(item: Prompt | StyleRef | SourceClip) -> str:
    return item.locator if isinstance(item, SourceClip) else item.origin


def _collect(items: Iterable[Item | InputError], limit: int | None, skip_bad: bool, what: str,
             where: str) -> tuple[list[Item], list[InputError]]:
    """Good items in order (the first ``limit`` good ones) and the bad ones met on the way.

    A repeated id is a bad item naming both origins. Bad items raise one :class:`BadInputsError`
    unless ``skip_bad``; no good item at all is always an error.
    """
    good: list[Item] = []
    bad: list[InputError] = []
    seen: dict[str, str] = {}
    for item in items:
        if isinstance(item, InputError):
            bad.append(item)
            continue
        if item.id in seen:
            bad.append(InputError(_origin(item), f"duplicate {what} id", field=repr(item.id),
                                  expected="ids unique within the set", found=f"also used by {seen[item.id]}"))
            continue
        seen[item.id] = _origin(item)
        good.append(item)
        if limit is not None and len(good) >= limit:
            break
    if bad and not skip_bad:
        raise BadInputsError(where, what, bad)
    if not good:
        raise InputError(where, f"no usable {what}s", expected=f"at least one {what}",
                         found=f"none ({len(bad)} bad)" if bad else "none")
    return good, bad


def _drain(report: ReadReport, done: int) -> tuple[list[InputError], int]:
    """The problems a reader recorded since the first ``done`` ones, and the new count."""
    new = report.skipped[done:]
    return [_as_error(s) for s in new], done + len(new)


def _is_local(fs: fsspec.AbstractFileSystem) -> bool:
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

def load_prompts(spec: str, split: str | None = None, limit: int | None = None, *,
                 corpus: str | os.PathLike[str], log: Log = print) -> list[Prompt]:
    """The prompts of ``spec``: ``"embedded"``, a HumanML3D directory, or a text file (local or URL).

    HumanML3D: one prompt per caption of every entry (whole clips and caption segments, in the
    reader's order: the split file's, or sorted ids without a split), ``id = "<entry>#<k>"``,
    ``frames`` = the entry's length capped at 196; for ``"embedded"`` a ``None`` split means the
    corpus's test split. Text file: one prompt per line, ``#`` comments and blank lines skipped, an
    optional ``<TAB><frames>`` suffix; ``id = "line<NNNNNN>"`` (1-based). ``limit`` keeps the first N.
    """
    _check_limit(limit, "prompts")
    if spec == EMBEDDED:
        root = ensure_corpus(corpus, "humanml3d", log)
        return _humanml3d_prompts(root, split or DEFAULT_EMBEDDED_SPLIT, limit, log)
    fs, path = fsspec.core.url_to_fs(str(spec))
    if not fs.exists(path):
        raise InputError(str(spec), "missing prompt source",
                         expected="'embedded', a HumanML3D directory or a text file of prompts")
    if fs.isdir(path):
        if not _is_local(fs):
            raise InputError(str(spec), "unsupported prompt source", expected="a local HumanML3D directory "
                             "or a text file (which may be a URL)", found="a remote directory")
        return _humanml3d_prompts(Path(path), split, limit, log)
    if split is not None:
        raise InputError(str(spec), "a prompt text file has no splits", field="prompt_split",
                         expected="null", found=repr(split))
    return _text_prompts(fs, path, str(spec), limit)


def _humanml3d_prompts(root: Path, split: str | None, limit: int | None, log: Log) -> list[Prompt]:
    ds = HumanML3D(root, split=split)
    _log_report(ds.report, f"prompts from {_where(root, split)}", log)
    prompts: list[Prompt] = []
    for entry in ds:
        texts = root / "texts" / f"{entry.clip_id}.txt"
        frames = min(entry.length, MAX_FRAMES)
        for k, caption in enumerate(entry.captions):
            prompts.append(Prompt(f"{entry.name}#{k}", caption.text, frames, f"{texts}, caption {k}"))
        if limit is not None and len(prompts) >= limit:
            break
    if ds.report.skipped:
        log(f"prompts from {_where(root, split)}: {len(ds.report.skipped)} files skipped "
            f"({', '.join(f'{kind}: {n}' for kind, n in ds.report.counts().items())}); "
            f"first: {ds.report.skipped[0].reason}")
    if not prompts:
        raise InputError(_where(root, split), "no prompts", expected="at least one captioned clip",
                         found=ds.report.summary().replace("\n", "; "))
    good, _ = _collect(prompts[:limit], None, False, "prompt", _where(root, split))
    return good


def _text_prompts(fs: fsspec.AbstractFileSystem, path: str, shown: str, limit: int | None) -> list[Prompt]:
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
    prompts: list[Prompt] = []
    # split("\n"), not splitlines(): line numbers must match what an editor shows.
    for lineno, line in enumerate(content.split("\n"), 1):
        line = line.rstrip("\r")
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        text, frames = _prompt_line(line, shown, lineno)
        prompts.append(Prompt(f"line{lineno:06d}", text, frames, f"{shown}:{lineno}"))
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

@dataclass
class _Clip:
    """One clip as a library gives it, before it becomes a StyleRef or a SourceClip."""

    name: str
    features: np.ndarray
    caption: str | None
    label: str | None
    locator: str
    origin: str


def _is_style100(path: Path) -> bool:
    return (path / "new_joint_vecs").is_dir() and (
        any(path.glob("100STYLE_name_dict*.txt")) or any(p for p in path.glob("*.json") if "style" in p.name.lower()))


def _library_clips(spec: str, split: str | None, min_frames: int, log: Log) -> Iterator[_Clip | InputError]:
    """The clips of any library, in order, with each bad file or row yielded (as an error) where it was met.

    A local HumanML3D directory is read with the HumanML3D reader (splits work, captions are read);
    anything else goes through :func:`~hyperlora_core.data.read_clip_library`, which has no splits.
    """
    fs, path = fsspec.core.url_to_fs(str(spec))
    if _is_local(fs) and (Path(path) / "new_joint_vecs").is_dir():
        yield from _humanml3d_clips(Path(path), split, min_frames, log)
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
            locator = f"{PARQUET}:{file}{_ROW_SEP}{row}"
        else:
            locator = f"{NPY}:{rec.source}"
        caption = rec.meta.get("prompt")
        if lib.kind == "humanml3d":
            caption = _first_caption(lib.fs, f"{lib.path}/texts/{rec.name}.txt")
        label = rec.meta.get("style_label") or rec.meta.get("style")
        yield _Clip(rec.name, rec.features, caption, label, locator, rec.source)
    errors, done = _drain(lib.report, done)
    yield from errors


# Longer HumanML3D-layout clips are still good inputs: they are cut to 196 frames, not rejected.
_NO_MAX = sys.maxsize


def _humanml3d_clips(root: Path, split: str | None, min_frames: int, log: Log) -> Iterator[_Clip | InputError]:
    root = Path(os.path.abspath(root))
    ds = HumanML3D(root, split=split, min_frames=min_frames, max_frames=_NO_MAX, texts=False)
    _log_report(ds.report, f"clips from {_where(root, split)}", log)
    fs = fsspec.filesystem("file")
    done = 0
    for entry in ds:
        errors, done = _drain(ds.report, done)
        yield from errors
        caption = _first_caption(fs, str(root / "texts" / f"{entry.clip_id}.txt"))
        yield _Clip(entry.name, entry.features, caption, None, f"{NPY}:{entry.source_path}", entry.source_path)
    errors, done = _drain(ds.report, done)
    yield from errors


def _cut(features: np.ndarray) -> np.ndarray:
    # A copy when cut, so the long original can be freed; read-only because StyleRef is frozen.
    out = features[:MAX_FRAMES].copy() if len(features) > MAX_FRAMES else features
    out.flags.writeable = False
    return out


# ---------------------------------------------------------------------------------------------- styles

def load_styles(spec: str, split: str | None = None, limit: int | None = None, *,
                corpus: str | os.PathLike[str], min_frames: int = MIN_FRAMES, skip_bad: bool = False,
                log: Log = print) -> tuple[list[StyleRef], list[InputError]]:
    """The style references of ``spec`` and the bad ones skipped (``[]`` unless ``skip_bad``).

    A 100STYLE directory (SMooDi layout; ``"embedded"`` = ``corpus/100style``) gives one reference per
    style, in the dataset's style order: the first clip on disk of that style, cut to 196 frames,
    ``id`` = its clip id, ``label`` = the style name (styles without a clip on disk are logged and
    left out). Any other clip library gives one reference per clip, ``id`` = its file-safe name,
    ``label`` = the record's ``style_label`` or ``style`` where it has one. Every reference must be
    finite ``(T, 263)`` with ``T >= min_frames``; ``limit`` keeps the first M good ones.
    """
    _check_limit(limit, "styles")
    where = _where(spec, split)
    if spec == EMBEDDED:
        root = ensure_corpus(corpus, "100style", log)
        where = _where(root, split)
        items: Iterator[StyleRef | InputError] = _style100_refs(root, split, min_frames, log)
    elif _is_style100(Path(spec)):
        items = _style100_refs(Path(spec), split, min_frames, log)
    else:
        items = (c if isinstance(c, InputError) else StyleRef(safe_name(c.name), c.label, _cut(c.features), c.origin)
                 for c in _library_clips(spec, split, min_frames, log))
    return _collect(items, limit, skip_bad, "style reference", where)


def _style100_refs(root: Path, split: str | None, min_frames: int, log: Log) -> Iterator[StyleRef | InputError]:
    ds = Style100(root, split=split, min_frames=min_frames)
    _log_report(ds.report, f"styles from {_where(root, split)}", log)
    firsts = {style: ids[0] for style in ds.styles() if (ids := ds.ids_for_style(style))}
    absent = [style for style in ds.styles() if style not in firsts]
    if absent:
        log(f"styles from {_where(root, split)}: {len(absent)} of {len(ds.styles())} styles have no clip on disk "
            f"and are left out (e.g. {absent[0]})")
    for style, clip_id in firsts.items():
        try:
            clip = ds.get(clip_id)
        except InputError as err:
            yield err
            continue
        yield StyleRef(safe_name(clip.id), style, _cut(clip.features), clip.source_path)


# ---------------------------------------------------------------------------------------------- sources

def load_sources(spec: str, split: str | None = None, limit: int | None = None, *,
                 corpus: str | os.PathLike[str], min_frames: int = MIN_FRAMES, skip_bad: bool = False,
                 log: Log = print) -> tuple[list[SourceClip], list[InputError]]:
    """The clips of a library to restyle (no features kept) and the bad ones skipped.

    ``spec`` is ``"embedded"`` (the corpus's HumanML3D, test split unless ``split`` says otherwise),
    a HumanML3D directory (one source per whole file, caption = its first whole-clip caption), a
    folder or file of ``.npy`` arrays, or Parquet clip shards (caption = the row's ``prompt``).
    Every clip is read once to validate it (finite ``(T, 263)``, ``T >= min_frames``); ``frames`` is
    its length capped at 196. ``limit`` keeps the first N good ones.
    """
    _check_limit(limit, "sources")
    if spec == EMBEDDED:
        root = ensure_corpus(corpus, "humanml3d", log)
        split = split or DEFAULT_EMBEDDED_SPLIT
        clips: Iterator[_Clip | InputError] = _humanml3d_clips(root, split, min_frames, log)
        where = _where(root, split)
    else:
        clips = _library_clips(spec, split, min_frames, log)
        where = _where(spec, split)
    items = (c if isinstance(c, InputError) else
             SourceClip(safe_name(c.name), c.caption, min(len(c.features), MAX_FRAMES), c.locator) for c in clips)
    return _collect(items, limit, skip_bad, "source clip", where)


def read_source_features(locator: str, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """The float32 ``(T, 263)`` features a :class:`SourceClip` locator names, cut to ``max_frames``.

    ``InputError`` naming the locator when it is malformed or its file (or row) is missing or bad.
    """
    kind, colon, rest = str(locator).partition(":")
    if not colon or not rest or kind not in (NPY, PARQUET):
        raise InputError(repr(locator), "bad source locator",
                         expected=f"'{NPY}:<path>' or '{PARQUET}:<path>{_ROW_SEP}<row>'", found=repr(locator))
    features = _read_npy(rest) if kind == NPY else _read_parquet_row(locator, rest)
    return np.ascontiguousarray(features[:max_frames])


def _read_npy(url: str) -> np.ndarray:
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


def _read_parquet_row(locator: str, rest: str) -> np.ndarray:
    url, sep, row_text = rest.rpartition(_ROW_SEP)
    if not sep or not row_text.isdigit():
        raise InputError(repr(locator), "bad source locator", expected=f"'{PARQUET}:<path>{_ROW_SEP}<row>'",
                         found=repr(locator))
    row = int(row_text)
    where = f"{url}, row {row}"
    fs, path = fsspec.core.url_to_fs(url)
    try:
        with fs.open(path, "rb") as f:
            pf = pq.ParquetFile(f)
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
