"""Reader for a HumanML3D directory in its official layout (EricGuo5513/HumanML3D).

Layout::

    root/new_joint_vecs/<id>.npy   (T, 263) features
    root/new_joints/<id>.npy       (T, 22, 3) joints, optional
    root/texts/<id>.txt            one ``caption#tokens#from#to`` line per caption
    root/Mean.npy, root/Std.npy    (263,) normalisation statistics
    root/{train,val,test,all}.txt  one id per line; ids starting with ``M`` are mirrored copies

Entries follow the reference loader: a whole file is kept when ``min_frames <= T < max_frames``;
captions with ``from#to`` of ``0#0`` (or NaN) describe the whole clip, any other caption describes
the frames ``int(from*20):int(to*20)`` and becomes its own entry, kept when its length is in range.
Segment entries get a deterministic name, ``<id>_seg<from>_<to>``, instead of the reference's random
letter prefix, so a rerun yields the same names. Reading is lazy: files are opened while iterating.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import InputError
from ..motion.skeleton import FEATURE_DIM, FPS, MIN_FRAMES
from ..arrays import (PROBLEM_BAD_NAME, PROBLEM_SHAPE, PROBLEM_UNREADABLE, check_features, check_joints, is_safe_id,
                     load_npy)
from .report import ReadReport

SPLITS = ("train", "val", "test", "all")
MAX_RAW_FRAMES = 200  # the reference keeps clips and segments shorter than this

PROBLEM_NO_CAPTIONS = "missing caption file"
PROBLEM_EMPTY_CAPTIONS = "empty caption file"
PROBLEM_NOT_UTF8 = "caption file is not UTF-8"
PROBLEM_BAD_CAPTION = "malformed caption line"
PROBLEM_BAD_STATS = "bad normalisation statistics"
STATS_FILES = ("Mean.npy", "Std.npy")


def is_mirrored(clip_id: str) -> bool:
    """True for the left/right mirrored copy of a clip (HumanML3D and 100STYLE prefix those ids with ``M``)."""
    return clip_id.startswith("M")


def base_id(clip_id: str) -> str:
    """The id of the original clip: ``M012314`` -> ``012314``; unmirrored ids are returned unchanged."""
    return clip_id[1:] if is_mirrored(clip_id) else clip_id


@dataclass(frozen=True)
class Caption:
    """One annotation: the sentence, its ``word/POS`` tokens, and the span it describes in seconds.

    ``start_s == end_s == 0.0`` means the whole clip (NaN in the file is read as 0.0, as the reference does).
    """

    text: str
    tokens: tuple[str, ...]
    start_s: float = 0.0
    end_s: float = 0.0

    @property
    def whole_clip(self) -> bool:
        return self.start_s == 0.0 and self.end_s == 0.0


@dataclass
class MotionEntry:
    """One trainable item: a whole clip or a captioned segment of one.

    ``name`` is unique in the dataset (the id, or ``<id>_seg<from>_<to>``); ``clip_id`` is the file
    it comes from; ``features`` is float32 ``(T, 263)``; ``joints`` is ``(T, 22, 3)`` when the reader
    was asked for joints and ``new_joints`` has them; ``start_frame`` is where a segment starts in the file.
    """

    name: str
    clip_id: str
    features: np.ndarray
    captions: list[Caption]
    source_path: str
    joints: np.ndarray | None = None
    start_frame: int = 0

    @property
    def length(self) -> int:
        return int(self.features.shape[0])

    @property
    def mirrored(self) -> bool:
        return is_mirrored(self.clip_id)


def segment_name(clip_id: str, start_s: float, end_s: float) -> str:
    """Deterministic name of a caption segment, e.g. ``012314_seg1.5_4``."""
    return f"{clip_id}_seg{start_s:g}_{end_s:g}"


def _parse_time(text: str, source: str, lineno: int, which: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if math.isnan(value):
        return 0.0
    if not math.isfinite(value) or value < 0:
        raise InputError(source, PROBLEM_BAD_CAPTION, field=f"line {lineno} ({which})",
                         expected="seconds >= 0 or nan", found=repr(text))
    return value


def parse_caption_line(line: str, source: str, lineno: int) -> Caption:
    """Parse one ``caption#tokens#from#to`` line; ``InputError`` naming ``source`` and ``lineno`` if malformed."""
    # Split from the right: tokens and times never contain '#', a free-text caption might.
    parts = line.rsplit("#", 3)
    if len(parts) != 4:
        raise InputError(source, PROBLEM_BAD_CAPTION, field=f"line {lineno}",
                         expected="caption#tokens#from#to", found=f"{len(parts)} '#'-separated fields")
    text, tokens_text, start, end = (p.strip() for p in parts)
    if not text:
        raise InputError(source, PROBLEM_BAD_CAPTION, field=f"line {lineno}", expected="a caption", found="none")
    tokens = tuple(tokens_text.split())
    bad = [t for t in tokens if not t.rpartition("/")[2] or "/" not in t]
    if not tokens or bad:
        raise InputError(source, PROBLEM_BAD_CAPTION, field=f"line {lineno} (tokens)",
                         expected="space-separated word/POS tokens", found=repr(bad[0] if bad else tokens_text))
    return Caption(text, tokens, _parse_time(start, source, lineno, "from"), _parse_time(end, source, lineno, "to"))


def read_caption_file(path: str | os.PathLike[str], report: ReadReport, strict: bool) -> list[Caption]:
    """All good captions of one ``texts/<id>.txt``; each problem goes through ``report.problem``."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        report.problem(InputError(source, PROBLEM_NO_CAPTIONS), strict)
        return []
    except OSError as exc:
        report.problem(InputError(source, PROBLEM_UNREADABLE, found=exc.strerror), strict)
        return []
    try:
        # utf-8-sig: a BOM left by an editor is not a problem.
        content = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        report.problem(InputError(source, PROBLEM_NOT_UTF8, expected="UTF-8 text",
                                  found=f"byte 0x{raw[exc.start]:02x} at offset {exc.start}"), strict)
        return []
    captions: list[Caption] = []
    lines = [(n, line) for n, line in enumerate(content.splitlines(), 1) if line.strip()]
    if not lines:
        report.problem(InputError(source, PROBLEM_EMPTY_CAPTIONS, expected="caption#tokens#from#to lines"), strict)
        return []
    for lineno, line in lines:
        try:
            captions.append(parse_caption_line(line, source, lineno))
        except InputError as err:
            report.problem(err, strict)
    return captions


def _read_stat(path: Path) -> np.ndarray:
    """One of ``Mean.npy`` / ``Std.npy`` as float32 ``(263,)`` finite values, else ``InputError`` naming it."""
    expected = f"({FEATURE_DIM},) statistics beside new_joint_vecs/"
    if not path.is_file():
        raise InputError(str(path), PROBLEM_BAD_STATS + ": missing file", expected=expected,
                         found="a folder" if path.exists() else "no file")
    try:
        arr = load_npy(path)
    except InputError as err:  # pickled, truncated, not numbers...
        raise InputError(str(path), f"{PROBLEM_BAD_STATS}: {err.problem}", expected=err.expected or expected,
                         found=err.found) from None
    if arr.shape != (FEATURE_DIM,):
        raise InputError(str(path), PROBLEM_BAD_STATS + ": wrong shape", expected=f"({FEATURE_DIM},)",
                         found=str(arr.shape))
    with np.errstate(over="ignore"):  # float64 beyond float32's range becomes inf, reported below
        arr = arr.astype(np.float32)
    bad = np.flatnonzero(~np.isfinite(arr))
    if len(bad):
        raise InputError(str(path), PROBLEM_BAD_STATS + ": non-finite values", expected="finite float32 values",
                         found=f"{len(bad)} values (e.g. index {bad[0]}: {arr[bad[0]]})")
    return arr


def read_id_list(path: str | os.PathLike[str]) -> list[str]:
    """Ids of a split file, one per line, blank lines ignored, duplicates dropped (order kept)."""
    source = str(path)
    try:
        content = Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(source, "missing split file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "unreadable split file", found=str(exc)) from None
    return list(dict.fromkeys(line.strip() for line in content.splitlines() if line.strip()))


class HumanML3D:
    """Lazy, validating reader of a HumanML3D directory.

    ``split`` is ``None`` (every ``new_joint_vecs/*.npy``) or a split name (``root/<split>.txt``);
    ids a split lists without a feature file are reported as missing. ``texts=False`` reads motions
    only (one whole-clip entry per file, no captions), e.g. to restyle a library. ``load_joints``
    also reads ``new_joints/<id>.npy`` where present. ``report`` describes the construction and the
    latest pass over the data; see :mod:`hyperlora_core.data.report` for the ``strict`` convention.
    """

    def __init__(self, root: str | os.PathLike[str], split: str | None = None, strict: bool = False,
                 min_frames: int = MIN_FRAMES, max_frames: int = MAX_RAW_FRAMES, *, texts: bool = True,
                 load_joints: bool = False):
        self.root = Path(root)
        self.split = split
        self.strict = strict
        self.min_frames = min_frames
        self.max_frames = max_frames
        self.texts = texts
        self.load_joints = load_joints
        self._stats: tuple[np.ndarray, np.ndarray] | None = None
        vec_dir = self.root / "new_joint_vecs"
        if not vec_dir.is_dir():
            raise InputError(str(self.root), "not a HumanML3D directory", expected="a new_joint_vecs/ folder",
                             found="none")
        on_disk = sorted(e.name[:-4] for e in os.scandir(vec_dir) if e.name.endswith(".npy") and e.is_file())
        self._base = ReadReport()
        if split is None:
            listed = on_disk
        else:
            if not is_safe_id(split):
                raise InputError(repr(split), PROBLEM_BAD_NAME, expected="a split name like " + "/".join(SPLITS))
            listed = read_id_list(self.root / f"{split}.txt")
        present = set(on_disk)
        self._ids: list[str] = []
        for clip_id in listed:
            if not is_safe_id(clip_id):
                self._base.problem(InputError(str(self.root / f"{split}.txt"), PROBLEM_BAD_NAME,
                                              found=repr(clip_id)), strict)
            elif clip_id in present:
                self._ids.append(clip_id)
            else:
                self._base.add_missing(clip_id, str(vec_dir / f"{clip_id}.npy"), strict,
                                       expected=f"a feature file for id listed in {split}.txt")
        self._id_set = frozenset(self._ids)
        self.report = self._fresh_report()

    def _fresh_report(self) -> ReadReport:
        return ReadReport().merge(self._base)

    # ---- index -----------------------------------------------------------------------------
    def ids(self) -> list[str]:
        """Ids of the split that have a feature file (missing ones are in ``report.missing``)."""
        return list(self._ids)

    def __len__(self) -> int:
        """Number of clip files; entries can be more (segments) or fewer (rejected files)."""
        return len(self._ids)

    def __contains__(self, clip_id: object) -> bool:
        return clip_id in self._id_set

    def available_splits(self) -> list[str]:
        """Split names whose ``<name>.txt`` exists in the root."""
        return [s for s in SPLITS if (self.root / f"{s}.txt").is_file()]

    def feature_path(self, clip_id: str) -> Path:
        return self.root / "new_joint_vecs" / f"{clip_id}.npy"

    # ---- reading ---------------------------------------------------------------------------
    def __iter__(self) -> Iterator[MotionEntry]:
        """Yield entries file by file; ``self.report`` is reset at the start of each pass."""
        self.report = report = self._fresh_report()
        for clip_id in self._ids:
            entries = self._read(clip_id, report, self.strict)
            report.loaded += len(entries)
            yield from entries

    def scan(self) -> ReadReport:
        """Read and check every file without keeping the arrays; return the report."""
        for _ in self:
            pass
        return self.report

    def entries_for(self, clip_id: str) -> list[MotionEntry]:
        """All entries (whole clip and segments) of one file; any problem raises ``InputError``."""
        if clip_id not in self:
            raise KeyError(f"{clip_id!r} is not an id of {self.root}" + (f" ({self.split})" if self.split else ""))
        return self._read(clip_id, ReadReport(), strict=True)

    def get(self, name: str) -> MotionEntry:
        """The entry called ``name``: an id (its whole-clip entry) or a segment name ``<id>_seg<from>_<to>``."""
        clip_id = name if name in self else name.split("_seg", 1)[0]
        for entry in self.entries_for(clip_id):
            if entry.name == name:
                return entry
        raise KeyError(f"{name!r}: no such entry in {self.feature_path(clip_id)} "
                       "(a file whose captions all describe segments has no whole-clip entry)")

    def _read(self, clip_id: str, report: ReadReport, strict: bool) -> list[MotionEntry]:
        path = self.feature_path(clip_id)
        try:
            features = check_features(load_npy(path), str(path), min_frames=self.min_frames,
                                      max_frames=self.max_frames)
            joints = self._joints(clip_id, len(features))
        except InputError as err:
            report.problem(err, strict)
            return []
        if not self.texts:
            return [MotionEntry(clip_id, clip_id, features, [], str(path), joints)]
        captions = read_caption_file(self.root / "texts" / f"{clip_id}.txt", report, strict)
        whole = [c for c in captions if c.whole_clip]
        entries = [MotionEntry(clip_id, clip_id, features, whole, str(path), joints)] if whole else []
        segments: dict[tuple[float, float], list[Caption]] = {}
        for caption in captions:
            if not caption.whole_clip:
                segments.setdefault((caption.start_s, caption.end_s), []).append(caption)
        for (start_s, end_s), caps in segments.items():
            lo, hi = int(start_s * FPS), int(end_s * FPS)
            seg = features[lo:hi]
            if not self.min_frames <= len(seg) < self.max_frames:
                report.filtered += 1
                continue
            entries.append(MotionEntry(segment_name(clip_id, start_s, end_s), clip_id, seg, caps, str(path),
                                       None if joints is None else joints[lo:hi], lo))
        return entries

    def _joints(self, clip_id: str, length: int) -> np.ndarray | None:
        if not self.load_joints:
            return None
        path = self.root / "new_joints" / f"{clip_id}.npy"
        if not path.is_file():
            return None
        joints = check_joints(load_npy(path), str(path), min_frames=0)
        if len(joints) != length:
            raise InputError(str(path), PROBLEM_SHAPE, expected=f"{length} frames like its feature file",
                             found=f"{len(joints)}")
        return joints

    # ---- normalisation ---------------------------------------------------------------------
    def mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        """``Mean.npy`` and ``Std.npy`` as float32 ``(263,)``; else the first of :meth:`statistics_problems`
        is raised (an ``InputError``)."""
        if self._stats is None:
            stats, problems = self._load_stats()
            if problems:
                raise problems[0]
            self._stats = stats
        return self._stats

    def statistics_problems(self) -> list[InputError]:
        """Every problem of ``Mean.npy`` and ``Std.npy`` (missing, unreadable, not ``(263,)``, non-finite,
        a std <= 0), each naming its file, what was expected and what was found; empty when both are usable.

        Reading clips never needs them (a folder used as prompts or sources may lack them); training
        and evaluation do, so ``hyperlora validate`` reports them and fails.
        """
        return self._load_stats()[1]

    def _load_stats(self) -> tuple[tuple[np.ndarray, np.ndarray] | None, list[InputError]]:
        arrays, problems = [], []
        for name in STATS_FILES:
            path = self.root / name
            try:
                arrays.append(_read_stat(path))
            except InputError as err:
                problems.append(err)
                arrays.append(None)
        std = arrays[1]
        if std is not None and (std <= 0).any():
            bad = np.flatnonzero(std <= 0)
            problems.append(InputError(str(self.root / STATS_FILES[1]), PROBLEM_BAD_STATS + ": std must be > 0",
                                       expected="every value > 0 (the features are divided by it)",
                                       found=f"{len(bad)} values <= 0 (e.g. index {bad[0]}: {std[bad[0]]:g})"))
        return (None if problems else (arrays[0], arrays[1])), problems

    def normalize(self, features: np.ndarray) -> np.ndarray:
        """``(features - Mean) / Std`` over the last axis (..., 263), float32."""
        mean, std = self.mean_std()
        return ((np.asarray(features, dtype=np.float32) - mean) / std).astype(np.float32)

    def denormalize(self, features: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalize`: ``features * Std + Mean``, float32."""
        mean, std = self.mean_std()
        return (np.asarray(features, dtype=np.float32) * std + mean).astype(np.float32)
