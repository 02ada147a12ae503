"""Train the SRA style classifier on a 100STYLE-layout directory (SMooDi ``train_style_classification.py``).

SMooDi trains :class:`~hyperlora_core.judges.classifier.StyleClassifier` with cross-entropy on its
100STYLE train split (AdamW, lr 1e-4, batch 128, 200 epochs). Here it is trained on **every** style of
the directory, seen and unseen alike -- the judge must recognise the unseen styles a stylized generator
is tested on -- and keeps part of the clips of each style aside to report its own accuracy:

* **Split** (deterministic, no seed): a clip and its mirrored copy (``M`` + id) form one group, so a
  mirror never leaks across; per style the groups are ordered by a sha256 of their id and the first
  ``floor(holdout * n + u)`` are held out, ``u`` in [0, 1) a sha256 of the style name -- a stochastic
  rounding that holds out ``holdout`` of the groups in expectation even for styles with 2 clips --
  but never every group of a style, so each style keeps a training clip.
* **Samples**: a style drawn uniformly, then one of its training clips, then a random window of
  ``L`` frames, ``L`` uniform in ``[min_frames, max_frames]`` (40..196, HumanML3D's length range;
  the whole clip if shorter); windows of a batch are padded and masked.
* **Normalisation**: the directory's own ``Mean.npy``/``Std.npy`` when present (SMooDi normalises with
  its dataset's), else the per-feature mean/std of the training clips' frames, with a std below 1e-6
  (a feature that never varies) replaced by 1 so it cannot blow up; stored with the model.
* **Loop**: the shared resumable :func:`~hyperlora_core.training.loop.train_loop` (Adam, grad clip 1).
* **Report**: top-1 on the training clips' windows, top-1/3/5 on the held-out clips' windows
  (``windows(clip, max_frames)``: consecutive, the last aligned to the end) and clip-level top-1 of
  :meth:`StyleClassifier.predict` (mean of window probabilities).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..arrays import load_npy
from ..data.humanml3d import base_id
from ..data.style100 import Style100, StyleClip, windows
from ..errors import InputError
from ..fileio import write_text
from ..motion.skeleton import FEATURE_DIM, MIN_FRAMES
from ..training.loop import LoopConfig, train_loop
from ..judges.classifier import CLASSIFIER_NAME, StyleClassifier, StyleClassifierConfig, TrainedStyleClassifier, pad_batch, save_classifier
from .metrics import topk_accuracy

__all__ = ["split_clip_ids", "train_style_classifier", "CLASSIFIER_NAME"]

_MIN_STD = 1e-6


def _unit(text: str) -> float:
    """A deterministic number in [0, 1) from a string (sha256; Python's hash() changes per process)."""
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "big") / 2.0 ** 64


def split_clip_ids(ids_by_style: dict[str, Sequence[str]], holdout: float) -> tuple[list[str], list[str]]:
    """``(train_ids, heldout_ids)``: the deterministic per-style split described in the module docstring."""
    if not isinstance(holdout, (int, float)) or not 0.0 <= holdout < 1.0:
        raise InputError("holdout", "held-out fraction out of range", expected="in [0, 1)", found=repr(holdout))
    train, held = [], []
    for style, ids in ids_by_style.items():
        groups = sorted({base_id(i) for i in ids}, key=lambda g: (_unit(f"clip:{g}"), g))
        n_hold = min(math.floor(holdout * len(groups) + _unit(f"style:{style}")), len(groups) - 1)
        out = set(groups[:max(n_hold, 0)])
        for i in ids:
            (held if base_id(i) in out else train).append(i)
    return train, held


def _dataset_stats(root: Path) -> tuple[np.ndarray, np.ndarray] | None:
    paths = [root / "Mean.npy", root / "Std.npy"]
    if not all(p.is_file() for p in paths):
        return None
    stats = []
    for p in paths:
        arr = load_npy(p).astype(np.float32)
        if arr.shape != (FEATURE_DIM,) or not np.isfinite(arr).all():
            raise InputError(str(p), "bad normalisation statistics", expected=f"finite ({FEATURE_DIM},)",
                             found=str(arr.shape))
        stats.append(arr)
    if (stats[1] <= 0).any():
        raise InputError(str(paths[1]), "bad normalisation statistics: std must be > 0",
                         found=f"{int((stats[1] <= 0).sum())} values <= 0")
    return stats[0], stats[1]


def _computed_stats(clips: Sequence[StyleClip]) -> tuple[np.ndarray, np.ndarray]:
    frames = np.concatenate([c.features for c in clips], axis=0).astype(np.float64)
    std = frames.std(axis=0)
    return frames.mean(axis=0).astype(np.float32), np.where(std < _MIN_STD, 1.0, std).astype(np.float32)


@torch.no_grad()
def _window_scores(model: StyleClassifier, clips: Sequence[np.ndarray], labels: Sequence[int],
                   batch_size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Logits and labels of every ``max_frames`` window of already normalised clips."""
    cut, lab = [], []
    for clip, y in zip(clips, labels):
        for w in windows(clip, model.cfg.max_frames):
            cut.append(w)
            lab.append(y)
    device = model.head.weight.device
    out = [model(*pad_batch(cut[s:s + batch_size], device)).float().cpu().numpy()
           for s in range(0, len(cut), batch_size)]
    return np.concatenate(out, axis=0), np.asarray(lab, dtype=np.int64)


def train_style_classifier(style_dir: str | os.PathLike, cfg: StyleClassifierConfig, steps: int, lr: float,
                           seed: int, run_dir: str | os.PathLike, holdout: float = 0.2,
                           log: Callable[[str], None] = print, *, batch_size: int = 32,
                           min_frames: int = MIN_FRAMES, device: str = "cpu",
                           ) -> tuple[TrainedStyleClassifier, dict]:
    """Train on every style of ``style_dir`` and return ``(classifier, report)``.

    ``cfg.num_classes`` is replaced by the number of styles that have clips (label order of the
    directory's index). The run resumes from ``run_dir/last`` (:func:`train_loop`) and ends by writing
    ``run_dir/style_classifier.{safetensors,json}`` (:func:`save_classifier`) and
    ``run_dir/style_classifier_report.json``. The report holds ``train_acc``, ``heldout_top1/3/5``
    (window level; None without held-out clips), ``heldout_clip_top1``, ``n_train``/``n_heldout``
    (clips), window counts, ``classes``, ``heldout_ids``, ``chance``, ``stats`` and ``seconds``.
    """
    started = time.perf_counter()
    for name, v in (("steps", steps), ("batch_size", batch_size), ("min_frames", min_frames)):
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise InputError(name, "must be a positive int", found=repr(v))
    root = Path(style_dir)
    ds = Style100(root)
    clips = {c.id: c for c in ds}
    by_style: dict[str, list[str]] = {}
    for c in clips.values():
        by_style.setdefault(c.style, []).append(c.id)
    classes = [s for s in ds.styles() if s in by_style]  # label order; a style with no clip cannot be learnt
    if len(classes) < 2:
        raise InputError(str(root), "too few styles with clips to train a classifier", expected=">= 2",
                         found=str(len(classes)))
    index = {s: i for i, s in enumerate(classes)}
    train_ids, held_ids = split_clip_ids({s: by_style[s] for s in classes}, holdout)
    if cfg.num_classes != len(classes):
        log(f"[style_classifier] num_classes set to {len(classes)} (the styles with clips in {root})")
        cfg = dataclasses.replace(cfg, num_classes=len(classes))

    stats = _dataset_stats(root)
    stats_source = "dataset" if stats is not None else "computed"
    mean, std = stats if stats is not None else _computed_stats([clips[i] for i in train_ids])
    norm = {i: ((c.features - mean) / std).astype(np.float32) for i, c in clips.items()}
    train_by_class = [[i for i in train_ids if clips[i].style == s] for s in classes]

    model = StyleClassifier(cfg).to(device)
    max_len = cfg.max_frames

    def step_fn(rng: np.random.Generator, step: int) -> dict[str, torch.Tensor]:
        batch, labels = [], []
        for c in rng.integers(0, len(classes), size=batch_size):
            pool = train_by_class[int(c)]
            feats = norm[pool[int(rng.integers(0, len(pool)))]]
            n = len(feats)
            length = int(rng.integers(min(min_frames, n), min(max_len, n) + 1))
            start = int(rng.integers(0, n - length + 1))
            batch.append(feats[start:start + length])
            labels.append(int(c))
        x, m = pad_batch(batch, device)
        y = torch.tensor(labels, device=device)
        logits = model(x, m)
        return {"loss": F.cross_entropy(logits, y), "acc": (logits.argmax(-1) == y).float().mean()}

    loop_cfg = LoopConfig(steps=steps, lr=lr, seed=seed, log_every=min(50, steps))
    train_loop(CLASSIFIER_NAME, run_dir, {"classifier": model}, list(model.parameters()), step_fn, loop_cfg, log)
    model.eval()

    report: dict = {"classes": classes, "chance": 1.0 / len(classes), "n_train": len(train_ids),
                    "n_heldout": len(held_ids), "heldout_ids": sorted(held_ids), "stats": stats_source,
                    "steps": steps}
    logits, labels = _window_scores(model, [norm[i] for i in train_ids], [index[clips[i].style] for i in train_ids])
    report["train_acc"] = topk_accuracy(logits, labels, ks=(1,))["top1"]
    report["n_train_windows"] = len(labels)
    trained = TrainedStyleClassifier(model, mean, std, classes)
    if held_ids:
        y_held = [index[clips[i].style] for i in held_ids]
        logits, labels = _window_scores(model, [norm[i] for i in held_ids], y_held)
        acc = topk_accuracy(logits, labels, ks=(1, 3, 5))
        report.update(heldout_top1=acc["top1"], heldout_top3=acc["top3"], heldout_top5=acc["top5"],
                      n_heldout_windows=len(labels))
        probs = trained.predict([clips[i].features for i in held_ids])
        report["heldout_clip_top1"] = float((probs.argmax(1) == np.asarray(y_held)).mean())
    else:
        report.update(heldout_top1=None, heldout_top3=None, heldout_top5=None, n_heldout_windows=0,
                      heldout_clip_top1=None)
    save_classifier(trained, run_dir, CLASSIFIER_NAME)
    report["seconds"] = round(time.perf_counter() - started, 3)
    write_text(Path(run_dir) / f"{CLASSIFIER_NAME}_report.json", json.dumps(report, indent=2) + "\n")
    shown = ", ".join(f"{k} {report[k]:.3f}" for k in ("train_acc", "heldout_top1", "heldout_top3", "heldout_top5")
                      if report[k] is not None)
    log(f"[{CLASSIFIER_NAME}] {len(classes)} styles, {len(train_ids)} train / {len(held_ids)} held-out clips: {shown}")
    return trained, report
