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

Each on-disk format is read by :mod:`~hyperlora_core.pipeline.source_formats`; this module picks the
reader a ``spec`` needs and turns its records into the inputs above.

Locators (strings, so a plan can ship them to workers):

* ``npy:<path or URL>`` — one ``.npy`` file of features ``(T, 263)`` or joints ``(T, 22, 3)``
  (joints are converted); HumanML3D clips are ``npy:<root>/new_joint_vecs/<id>.npy``;
* ``parquet:<path or URL>::<row>`` — row ``<row>`` (0-based, over the whole file) of a clip shard;
  the row number follows the *last* ``::``, since fsspec chained URLs contain ``::`` themselves.

Local paths in locators are absolute, so a worker with another working directory reads the same file.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence, TypeVar

import fsspec
import numpy as np

from ..arrays import safe_name
from ..data.corpus import write_corpus
from ..errors import InputError
from ..shards.write import check_writable
from ..motion.skeleton import MAX_FRAMES, MIN_FRAMES
from .source_formats import (NPY, PARQUET, ROW_SEP, LibraryClip, Log, PromptRecord, humanml3d_clips, humanml3d_prompts,
                             is_local, is_style100, library_clips, read_npy, read_parquet_row, source_label,
                             style100_clips, text_prompts)

__all__ = ["Prompt", "StyleRef", "SourceClip", "BadInputsError", "load_prompts", "load_styles", "load_sources",
           "read_source_features", "ensure_corpus", "EMBEDDED", "DEFAULT_EMBEDDED_SPLIT"]

EMBEDDED = "embedded"
DEFAULT_EMBEDDED_SPLIT = "test"  # "embedded" prompts and sources come from the corpus's test split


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
    the style name as ``label`` where the source knows it, the ``origin`` file, and the clip's ``caption`` where
    the source has one (a reference fit with ``reference_fit_prompt="caption"`` conditions on it)."""

    id: str
    label: str | None
    features: np.ndarray
    origin: str
    caption: str | None = None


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
        check_writable(str(root))  # an unwritable --corpus is one clear error, not a traceback midway
        try:
            write_corpus(root)
        except OSError as exc:
            raise InputError(str(root), "cannot write the embedded corpus", field="corpus",
                             expected="a writable folder", found=f"{type(exc).__name__}: {exc}") from None
    return root / part


def _check_limit(limit: int | None, name: str) -> None:
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise InputError(name, "bad limit", expected="a positive integer or None", found=repr(limit))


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


def _cut(features: np.ndarray) -> np.ndarray:
    # A copy when cut, so the long original can be freed; read-only because StyleRef is frozen.
    out = features[:MAX_FRAMES].copy() if len(features) > MAX_FRAMES else features
    out.flags.writeable = False
    return out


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
        if not is_local(fs):
            raise InputError(str(spec), "unsupported prompt source", expected="a local HumanML3D directory "
                             "or a text file (which may be a URL)", found="a remote directory")
        return _humanml3d_prompts(Path(path), split, limit, log)
    if split is not None:
        raise InputError(str(spec), "a prompt text file has no splits", field="prompt_split",
                         expected="null", found=repr(split))
    return [_prompt(record) for record in text_prompts(fs, path, str(spec), limit)]


def _humanml3d_prompts(root: Path, split: str | None, limit: int | None, log: Log) -> list[Prompt]:
    """HumanML3D's prompts, all good or an error: a repeated id is never skipped."""
    prompts = [_prompt(record) for record in humanml3d_prompts(root, split, limit, log)]
    good, _ = _collect(prompts, None, False, "prompt", source_label(root, split))
    return good


def _prompt(record: PromptRecord) -> Prompt:
    return Prompt(record.id, record.text, record.frames, record.origin)


# ---------------------------------------------------------------------------------------------- styles

def load_styles(spec: str, split: str | None = None, limit: int | None = None, *,
                corpus: str | os.PathLike[str], min_frames: int = MIN_FRAMES, skip_bad: bool = False,
                log: Log = print, labels: Sequence[str] | None = None) -> tuple[list[StyleRef], list[InputError]]:
    """The style references of ``spec`` and the bad ones skipped (``[]`` unless ``skip_bad``).

    A 100STYLE directory (SMooDi layout; ``"embedded"`` = ``corpus/100style``) gives one reference per
    style, in the dataset's style order: the first clip on disk of that style, cut to 196 frames,
    ``id`` = its clip id, ``label`` = the style name (styles without a clip on disk are logged and
    left out). Any other clip library gives one reference per clip, ``id`` = its file-safe name,
    ``label`` = the record's ``style_label`` or ``style`` where it has one. Every reference must be
    finite ``(T, 263)`` with ``T >= min_frames``; ``labels`` keeps only references with one of those
    style labels (before ``limit``), ``limit`` keeps the first M good ones.
    """
    _check_limit(limit, "styles")
    where = source_label(spec, split)
    if spec == EMBEDDED:
        root = ensure_corpus(corpus, "100style", log)
        where = source_label(root, split)
        clips: Iterator[LibraryClip | InputError] = style100_clips(root, split, min_frames, log)
    elif is_style100(Path(spec)):
        clips = style100_clips(Path(spec), split, min_frames, log)
    else:
        clips = library_clips(spec, split, min_frames, log)
    if labels is not None:
        wanted = set(labels)
        clips = (c for c in clips if isinstance(c, InputError) or c.label in wanted)
        where = f"{where} (styles {', '.join(sorted(wanted))})"
    items = (c if isinstance(c, InputError) else
             StyleRef(safe_name(c.name), c.label, _cut(c.features), c.origin, c.caption) for c in clips)
    return _collect(items, limit, skip_bad, "style reference", where)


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
        clips: Iterator[LibraryClip | InputError] = humanml3d_clips(root, split, min_frames, log)
        where = source_label(root, split)
    else:
        clips = library_clips(spec, split, min_frames, log)
        where = source_label(spec, split)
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
                         expected=f"'{NPY}:<path>' or '{PARQUET}:<path>{ROW_SEP}<row>'", found=repr(locator))
    features = read_npy(rest) if kind == NPY else read_parquet_row(locator, rest)
    return np.ascontiguousarray(features[:max_frames])
