"""Reader for 100STYLE in the SMooDi layout (neu-vi/SMooDi, junhyukjeon/style-salad).

Layout::

    root/new_joint_vecs/<id>.npy        (T, 263) features, float64 in the released data
    root/100STYLE_name_dict*.txt        ``id file.bvh label`` lines; ids starting with M are mirrored copies
    root/*style*.json                   style name -> ids (e.g. 100style_smoodi.json)
    root/*content*.json                 content code (BR, BW, FR, FW, ID, SR, SW, TR1) -> ids
    root/splits.json, root/<split>.txt  optional id lists; root/unseen_styles.txt optional style names

File names like ``Aeroplane_BR_00.bvh`` give the style name and the content code. 100STYLE clips are
longer than the 196 frames a model takes, so :func:`crop`, :func:`random_crop` and :func:`windows`
cut them; all are deterministic except :func:`random_crop`, which takes an explicit Generator.
Ids the name dictionary lists without a file are reported as missing, never fatal (unless strict).
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, TypeVar, Union

import numpy as np

from ..errors import InputError
from ..motion.skeleton import MAX_FRAMES, MIN_FRAMES
from ..arrays import PROBLEM_UNREADABLE, check_features, is_safe_id, load_npy
from .humanml3d import is_mirrored, read_id_list
from .report import ReadReport

CONTENT_CODES = ("BR", "BW", "FR", "FW", "ID", "SR", "SW", "TR1")
PROBLEM_BAD_INDEX = "malformed index line"
PROBLEM_BAD_JSON = "malformed JSON index"
PROBLEM_UNKNOWN_STYLE = "unknown style"

# Captions for 100STYLE content codes (100STYLE has no texts; these follow HumanML3D's voice).
CONTENT_CAPTIONS: dict[str, tuple[str, ...]] = {
    "FW": ("a person walks forward.", "someone is walking straight ahead.", "a person takes several steps forward."),
    "BW": ("a person walks backward.", "someone takes a few steps back.", "a person is walking backwards."),
    "FR": ("a person runs forward.", "someone is running straight ahead.", "a person jogs forward."),
    "BR": ("a person runs backward.", "someone is running backwards.", "a person quickly moves backward."),
    "SW": ("a person walks sideways.", "someone sidesteps to the side.", "a person steps sideways."),
    "SR": ("a person runs sideways.", "someone shuffles quickly to the side.", "a person moves fast sideways."),
    "ID": ("a person stands still.", "someone is standing idle.", "a person stands in place and looks around."),
    "TR1": ("a person turns around.", "someone walks and turns.", "a person walks in a circle."),
}
GENERIC_CAPTION = "a person moves."


def content_caption(content: str | None) -> str:
    """The caption a clip of content code ``content`` is given where it has no text of its own (the first of
    its content's captions; ``GENERIC_CAPTION`` for an unknown code)."""
    return CONTENT_CAPTIONS.get(content or "", (GENERIC_CAPTION,))[0]


# Lenient on purpose: the released filtered name dictionary has a corrupted entry
# ("Zombie_BR_03.b037912vh"); its prefix still names the style and the content.
_BVH_NAME = re.compile(r"^(?P<style>[A-Za-z]+)_(?P<content>[A-Z]+[0-9]*)_(?P<take>\d+)")


@dataclass(frozen=True)
class StyleInfo:
    """Metadata of one 100STYLE id: its BVH file name (if known), style, integer label and content code."""

    id: str
    style: str
    label: int
    content: str | None
    bvh: str | None = None

    @property
    def mirrored(self) -> bool:
        return is_mirrored(self.id)


@dataclass
class StyleClip:
    """A loaded style reference: float32 ``(T, 263)`` features plus its labels.

    ``start_frame`` is where this clip starts in its file after :func:`crop` or :func:`windows`.
    """

    id: str
    style: str
    label: int
    content: str | None
    features: np.ndarray
    source_path: str
    start_frame: int = 0

    @property
    def length(self) -> int:
        return int(self.features.shape[0])

    @property
    def mirrored(self) -> bool:
        return is_mirrored(self.id)


Clip = TypeVar("Clip", bound=Union[StyleClip, np.ndarray])


def parse_bvh_name(name: str) -> tuple[str, str, int] | None:
    """``"Aeroplane_BR_00.bvh"`` -> ``("Aeroplane", "BR", 0)``; ``None`` when the name has no such prefix."""
    m = _BVH_NAME.match(name)
    return (m["style"], m["content"], int(m["take"])) if m else None


def _cut(clip: Clip, offset: int, length: int) -> Clip:
    if isinstance(clip, StyleClip):
        return dataclasses.replace(clip, features=clip.features[offset:offset + length],
                                   start_frame=clip.start_frame + offset)
    return clip[offset:offset + length]


def _frames(clip: StyleClip | np.ndarray) -> int:
    return int((clip.features if isinstance(clip, StyleClip) else np.asarray(clip)).shape[0])


def crop(clip: Clip, length: int = MAX_FRAMES, offset: int = 0) -> Clip:
    """Frames ``offset:offset+length`` of a clip (a :class:`StyleClip` or a ``(T, ...)`` array).

    A clip no longer than ``length`` is returned whole (only ``offset=0`` is valid then).
    """
    n = _frames(clip)
    top = max(n - length, 0)
    if length < 1 or not 0 <= offset <= top:
        raise ValueError(f"crop: offset must be in [0, {top}] and length >= 1 for a {n}-frame clip, "
                         f"got offset={offset}, length={length}")
    return _cut(clip, offset, length)


def random_crop(clip: Clip, length: int, rng: np.random.Generator) -> Clip:
    """A crop at an offset drawn from ``rng`` (explicit, so that seeding decides the result)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"random_crop: rng must be a numpy Generator, got {type(rng).__name__}")
    return crop(clip, length, int(rng.integers(0, max(_frames(clip) - length, 0) + 1)))


def windows(clip: Clip, length: int = MAX_FRAMES, stride: int | None = None) -> list[Clip]:
    """Cut a clip into ``length``-frame windows starting every ``stride`` frames (default: ``length``).

    The last window is aligned to the clip's end so that no tail frames are lost; a clip no longer
    than ``length`` gives one window, itself.
    """
    stride = length if stride is None else stride
    if length < 1 or stride < 1:
        raise ValueError(f"windows: length and stride must be >= 1, got {length}, {stride}")
    n = _frames(clip)
    if n <= length:
        return [clip]
    starts = list(range(0, n - length + 1, stride))
    if starts[-1] + length < n:
        starts.append(n - length)
    return [_cut(clip, s, length) for s in starts]


def _read_json_index(path: Path, report: ReadReport, strict: bool) -> dict[str, list[str]] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        report.problem(InputError(str(path), PROBLEM_UNREADABLE, expected="a JSON object",
                                  found=str(exc)), strict)
        return None
    ok = isinstance(data, dict) and all(
        isinstance(v, list) and all(isinstance(i, str) for i in v) for v in data.values())
    if not ok:
        report.problem(InputError(str(path), PROBLEM_BAD_JSON, expected="an object of name -> list of id strings",
                                  found=type(data).__name__), strict)
        return None
    return data


class Style100:
    """Lazy, validating reader of 100STYLE features with style labels and content codes.

    ``name_dict`` picks a name dictionary when the root has several (default: the ``_Filter`` one if
    present, else the first by name). ``split`` restricts the ids to those of ``splits.json[split]``
    or ``<split>.txt``. ``report`` covers construction (missing ids) and the latest pass over the data.
    """

    def __init__(self, root: str | os.PathLike[str], strict: bool = False, *, split: str | None = None,
                 name_dict: str | os.PathLike[str] | None = None, min_frames: int = MIN_FRAMES):
        self.root = Path(root)
        self.strict = strict
        self.min_frames = min_frames
        vec_dir = self.root / "new_joint_vecs"
        if not vec_dir.is_dir():
            raise InputError(str(self.root), "not a 100STYLE directory", expected="a new_joint_vecs/ folder",
                             found="none")
        self._base = ReadReport()
        self._info: dict[str, StyleInfo] = {}
        self._load_index(name_dict)
        on_disk = {e.name[:-4] for e in os.scandir(vec_dir) if e.name.endswith(".npy") and e.is_file()}
        wanted = list(self._info) if split is None else self._split_list(split)
        self._ids = []
        for clip_id in wanted:
            if clip_id in on_disk and clip_id in self._info:
                self._ids.append(clip_id)
            elif clip_id not in self._info:
                self._base.note(f"split {split!r} lists id {clip_id} that no index describes; ignored")
            else:
                self._base.add_missing(clip_id, str(vec_dir / f"{clip_id}.npy"), strict,
                                       expected="a feature file for an id in the name dictionary")
        unlisted = sorted(on_disk - set(self._info))
        if unlisted:
            self._base.note(f"{len(unlisted)} feature files not in any index were ignored (e.g. {unlisted[0]}.npy)")
        self._id_set = frozenset(self._ids)
        self.report = ReadReport().merge(self._base)

    # ---- index -----------------------------------------------------------------------------
    def _pick_name_dict(self, name_dict: str | os.PathLike[str] | None) -> Path | None:
        if name_dict is not None:
            path = Path(name_dict)
            return path if path.is_absolute() else self.root / path
        found = sorted(self.root.glob("100STYLE_name_dict*.txt"))
        if len(found) > 1:
            filtered = [p for p in found if "Filter" in p.name]
            chosen = (filtered or found)[0]
            self._base.note(f"several name dictionaries; used {chosen.name}")
            return chosen
        return found[0] if found else None

    def _load_index(self, name_dict: str | os.PathLike[str] | None) -> None:
        style_map: dict[str, list[str]] = {}
        content_map: dict[str, list[str]] = {}
        for path in sorted(self.root.glob("*.json")):
            lower = path.name.lower()
            if lower == "splits.json":
                continue
            data = _read_json_index(path, self._base, self.strict)
            if data is None:
                continue
            if "content" in lower or (data and set(data) <= set(CONTENT_CODES)):
                content_map.update(data)
            elif "style" in lower:
                style_map.update(data)
        rows = self._read_name_dict(self._pick_name_dict(name_dict))
        if not rows and not style_map:
            raise InputError(str(self.root), "not a 100STYLE directory",
                             expected="a 100STYLE_name_dict*.txt or a *style*.json index", found="neither")
        content_of = {i: code for code, ids in content_map.items() for i in ids}
        labels: dict[str, int] = {}
        for clip_id, bvh, style, label in rows:
            if labels.setdefault(style, label) != label:
                self._base.note(f"style {style} has several labels in the name dictionary; kept {labels[style]}")
        for style in sorted(set(style_map) - set(labels)):
            labels[style] = max(labels.values(), default=-1) + 1
        self._labels = dict(sorted(labels.items(), key=lambda kv: kv[1]))
        disagree = 0
        json_style = {i: s for s, ids in style_map.items() for i in ids}
        for clip_id, bvh, style, _ in rows:
            disagree += clip_id in json_style and json_style[clip_id] != style
            parsed = parse_bvh_name(bvh)
            content = content_of.get(clip_id, parsed[1] if parsed else None)
            self._info.setdefault(clip_id, StyleInfo(clip_id, style, self._labels[style], content, bvh))
        for clip_id, style in json_style.items():
            if clip_id not in self._info:
                self._info[clip_id] = StyleInfo(clip_id, style, self._labels[style], content_of.get(clip_id))
        if disagree:
            self._base.note(f"{disagree} ids have a different style in the JSON index; the name dictionary wins")

    def _read_name_dict(self, path: Path | None) -> list[tuple[str, str, str, int]]:
        if path is None:
            return []
        try:
            lines = path.read_text(encoding="utf-8-sig").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(str(path), PROBLEM_UNREADABLE, found=str(exc)) from None
        rows, odd = [], []
        for lineno, line in enumerate(lines, 1):
            fields = line.split()
            if not fields:
                continue
            parsed = parse_bvh_name(fields[1]) if len(fields) == 3 else None
            if parsed is None or not fields[2].lstrip("-").isdigit() or not is_safe_id(fields[0]):
                self._base.problem(InputError(str(path), PROBLEM_BAD_INDEX, field=f"line {lineno}",
                                              expected="'<id> <Style>_<CONTENT>_<take>.bvh <label>'",
                                              found=repr(line.strip())), self.strict)
                continue
            if not fields[1].endswith(".bvh"):
                odd.append(f"line {lineno}: {fields[1]!r}")
            rows.append((fields[0], fields[1], parsed[0], int(fields[2])))
        if odd:
            self._base.note(f"{len(odd)} malformed .bvh names in {path.name} ({odd[0]}); "
                            "style and content were read from their prefix")
        return rows

    def _split_list(self, split: str) -> list[str]:
        splits_json = self.root / "splits.json"
        if splits_json.is_file():
            data = _read_json_index(splits_json, ReadReport(), strict=True)
            if data is not None and split in data:
                return list(dict.fromkeys(data[split]))
        if not is_safe_id(split):
            raise InputError(repr(split), "unsafe split name")
        return read_id_list(self.root / f"{split}.txt")

    def ids(self) -> list[str]:
        """Ids with a feature file, in index order (the missing ones are in ``report.missing``)."""
        return list(self._ids)

    def __len__(self) -> int:
        return len(self._ids)

    def __contains__(self, clip_id: object) -> bool:
        return clip_id in self._id_set

    def info(self, clip_id: str) -> StyleInfo:
        """Metadata of any indexed id, with or without a file; ``KeyError`` for an unknown id."""
        return self._info[clip_id]

    def styles(self) -> list[str]:
        """Every style name the indexes know, in label order."""
        return list(self._labels)

    def labels(self) -> dict[str, int]:
        """Style name -> integer label (the name dictionary's labels)."""
        return dict(self._labels)

    def ids_for_style(self, name: str, include_missing: bool = False) -> list[str]:
        """Ids of style ``name`` (only those with a file unless ``include_missing``); ``KeyError`` if unknown."""
        if name not in self._labels:
            raise KeyError(f"unknown style {name!r}; known: {', '.join(list(self._labels)[:8])}, ...")
        pool = self._info if include_missing else self._ids
        return [i for i in pool if self._info[i].style == name]

    def ids_for_content(self, code: str, include_missing: bool = False) -> list[str]:
        """Ids with content code ``code`` (BR, BW, FR, FW, ID, SR, SW, TR1)."""
        pool = self._info if include_missing else self._ids
        return [i for i in pool if self._info[i].content == code]

    def unseen_styles(self) -> list[str]:
        """Style names listed in ``unseen_styles.txt`` (one per line, ``#`` comments), or ``[]`` without one.

        Names no index knows are problems (raised in strict mode, recorded in ``report`` otherwise).
        """
        path = self.root / "unseen_styles.txt"
        if not path.is_file():
            return []
        try:
            lines = path.read_text(encoding="utf-8-sig").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(str(path), PROBLEM_UNREADABLE, expected="UTF-8 text", found=str(exc)) from None
        names = [line.split("#", 1)[0].strip() for line in lines]
        known = []
        for lineno, name in enumerate(names, 1):
            if not name:
                continue
            if name in self._labels:
                known.append(name)
            else:
                self.report.problem(InputError(str(path), PROBLEM_UNKNOWN_STYLE, field=f"line {lineno}",
                                               expected="a style name of the index", found=repr(name)), self.strict)
        return list(dict.fromkeys(known))

    # ---- reading ---------------------------------------------------------------------------
    def feature_path(self, clip_id: str) -> Path:
        return self.root / "new_joint_vecs" / f"{clip_id}.npy"

    def _load(self, clip_id: str) -> StyleClip:
        path = self.feature_path(clip_id)
        # Released 100STYLE features are float64; check_features casts them to float32.
        features = check_features(load_npy(path), str(path), min_frames=self.min_frames)
        info = self._info[clip_id]
        return StyleClip(clip_id, info.style, info.label, info.content, features, str(path))

    def get(self, clip_id: str) -> StyleClip:
        """Load one clip whole; ``KeyError`` if it is not an available id, ``InputError`` if its file is bad."""
        if clip_id not in self:
            raise KeyError(f"{clip_id!r} has no feature file in {self.root / 'new_joint_vecs'}")
        return self._load(clip_id)

    def __iter__(self) -> Iterator[StyleClip]:
        """Yield every available clip whole (cut them with :func:`windows`); resets ``report``."""
        self.report = report = ReadReport().merge(self._base)
        for clip_id in self._ids:
            try:
                clip = self._load(clip_id)
            except InputError as err:
                report.problem(err, self.strict)
                continue
            report.loaded += 1
            yield clip

    def scan(self) -> ReadReport:
        """Read and check every available file; return the report."""
        for _ in self:
            pass
        return self.report
