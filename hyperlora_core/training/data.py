"""Training data from the readers: content clips with captions, style clips grouped by style.

Clips are cut to the VAE's time unit (4 frames) and at most 196 frames, normalised with the
dataset's Mean/Std, and padded per batch with a frame mask. Style batches follow the paper's
adapter recipe (docs/design.md §4, Training): ``n_styles`` styles × ``per_style`` clips, each target paired
with a *different* clip of the same style as its reference, with different content where the style
has it, so the adapter cannot copy content from the reference.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data import HumanML3D, Style100
from ..data.style100 import CONTENT_CAPTIONS, GENERIC_CAPTION
from ..data.humanml3d import read_caption_file
from ..data.report import ReadReport
from ..errors import InputError
from ..motion.skeleton import FRAME_UNIT, MAX_FRAMES, MIN_FRAMES



def _captions(texts: Path, clip_id: str) -> tuple[str, ...] | None:
    """The captions of ``texts/<id>.txt`` when the folder has that file (a bad line raises, naming it)."""
    path = texts / f"{clip_id}.txt"
    if not path.is_file():
        return None
    caps = tuple(c.text for c in read_caption_file(path, ReadReport(), strict=True))
    if not caps:
        raise InputError(str(path), "a caption file without captions", expected="caption lines", found="none")
    return caps


def unit_length(n: int, max_frames: int = MAX_FRAMES) -> int:
    """Largest multiple of the VAE unit that fits in ``n`` and ``max_frames``."""
    return (min(n, max_frames) // FRAME_UNIT) * FRAME_UNIT


@dataclass
class Batch:
    """Padded, normalised features ``[B, T, 263]`` with ``mask [B, T]`` (True = real frame)."""

    features: np.ndarray
    mask: np.ndarray
    lengths: np.ndarray
    texts: list[str]
    labels: np.ndarray | None = None  # style labels, for SupCon
    reference: "Batch | None" = None  # the style references of a style batch


def pad_batch(clips: list[np.ndarray], texts: list[str], labels: np.ndarray | None = None) -> Batch:
    lengths = np.array([len(c) for c in clips], dtype=np.int64)
    T = int(lengths.max())
    feats = np.zeros((len(clips), T, clips[0].shape[1]), dtype=np.float32)
    mask = np.zeros((len(clips), T), dtype=bool)
    for i, c in enumerate(clips):
        feats[i, : len(c)] = c
        mask[i, : len(c)] = True
    return Batch(feats, mask, lengths, texts, labels)


def random_window(features: np.ndarray, rng: np.random.Generator, max_frames: int = MAX_FRAMES,
                  min_frames: int = MIN_FRAMES) -> np.ndarray:
    """A random crop of unit length: the whole clip when it fits, else a window of ``max_frames``."""
    n = unit_length(len(features), max_frames)
    if n < unit_length(min_frames):
        raise ValueError(f"clip of {len(features)} frames is shorter than {min_frames}")
    start = int(rng.integers(0, len(features) - n + 1))
    return features[start : start + n]


class ContentSet:
    """Captioned content clips of a HumanML3D-layout directory (one split), normalised in memory."""

    def __init__(self, root, split: str = "train", mean: np.ndarray | None = None, std: np.ndarray | None = None):
        ds = HumanML3D(root, split=split)
        self.mean, self.std = (mean, std) if mean is not None else ds.mean_std()
        self.clips: list[np.ndarray] = []
        self.captions: list[list[str]] = []
        for entry in ds:
            if not entry.captions:
                continue
            self.clips.append(((entry.features - self.mean) / self.std).astype(np.float32))
            self.captions.append([c.text for c in entry.captions])
        self.report = ds.report
        if not self.clips:
            raise ValueError(f"{root}: no captioned clips in split {split!r} ({self.report.summary()})")

    def __len__(self) -> int:
        return len(self.clips)

    def sample(self, rng: np.random.Generator, batch_size: int, text_dropout: float = 0.0,
               max_frames: int = MAX_FRAMES) -> Batch:
        idx = rng.integers(0, len(self.clips), size=batch_size)
        clips = [random_window(self.clips[i], rng, max_frames) for i in idx]
        texts = []
        for i in idx:
            caps = self.captions[i]
            text = caps[int(rng.integers(len(caps)))]
            texts.append("" if rng.random() < text_dropout else text)
        return pad_batch(clips, texts)


class StyleSet:
    """Style clips of 100STYLE-layout directories grouped by style, normalised with the content statistics.

    ``extra`` adds more folders of the same layout and labels (``data.corpus.style_contents``: the styles on
    non-locomotion content). A clip with a ``texts/<id>.txt`` beside its features (HumanML3D caption lines)
    is captioned from it; the others from their content code.
    """

    def __init__(self, root, mean: np.ndarray, std: np.ndarray, styles: list[str] | None = None,
                 exclude: list[str] | None = None, extra: tuple = ()):
        wanted = set(styles) if styles is not None else None
        excluded = set(exclude or ())
        self.mean, self.std = mean, std
        self.by_style: dict[str, list[tuple[np.ndarray, str | None, tuple[str, ...] | None]]] = {}
        self.labels: dict[str, int] = {}
        self.report = None
        for folder in (root, *extra):
            ds = Style100(folder)
            texts = Path(folder) / "texts"
            for clip in ds:
                if (wanted is not None and clip.style not in wanted) or clip.style in excluded:
                    continue
                if clip.length < MIN_FRAMES:
                    continue
                if self.labels.setdefault(clip.style, clip.label) != clip.label:
                    raise InputError(str(folder), "a style has another label than in the first folder",
                                     field=clip.style, expected=str(self.labels[clip.style]), found=str(clip.label))
                norm = ((clip.features - mean) / std).astype(np.float32)
                self.by_style.setdefault(clip.style, []).append((norm, clip.content, _captions(texts, clip.id)))
            self.report = ds.report if self.report is None else self.report.merge(ds.report)
        self.styles = sorted(s for s, clips in self.by_style.items() if len(clips) >= 2)
        if not self.styles:
            raise ValueError(f"{root}: no style with at least two usable clips ({self.report.summary()})")

    def sample(self, rng: np.random.Generator, n_styles: int = 16, per_style: int = 4,
               text_dropout: float = 0.1, max_frames: int = MAX_FRAMES) -> Batch:
        """Targets with captions from their content code, and a same-style reference per target."""
        chosen = rng.choice(len(self.styles), size=min(n_styles, len(self.styles)), replace=False)
        targets, refs, texts, labels = [], [], [], []
        for si in chosen:
            style = self.styles[int(si)]
            clips = self.by_style[style]
            for _ in range(per_style):
                ti = int(rng.integers(len(clips)))
                target, content, own_captions = clips[ti]
                others = [k for k in range(len(clips)) if k != ti and clips[k][1] != content]
                others = others or [k for k in range(len(clips)) if k != ti]
                ref = clips[int(rng.choice(others))][0]
                targets.append(random_window(target, rng, max_frames))
                refs.append(random_window(ref, rng, max_frames))
                caps = own_captions or CONTENT_CAPTIONS.get(content or "", (GENERIC_CAPTION,))
                texts.append("" if rng.random() < text_dropout else caps[int(rng.integers(len(caps)))])
                labels.append(self.labels[style])
        lab = np.array(labels, dtype=np.int64)
        batch = pad_batch(targets, texts, lab)
        batch.reference = pad_batch(refs, [""] * len(refs), lab)
        return batch
