"""Training the text–motion evaluator of :mod:`.evaluator` on a HumanML3D-layout directory, and its
retrieval report (docs/design.md §6: R-Precision top-1/2/3 and MM Dist, computed as the T2M evaluation does).

Training (contrastive, the design is argued in :mod:`.evaluator`): each step draws ``batch_size``
distinct clips of the train split, one random caption of each (as T2M's ``Text2MotionDatasetV2`` does),
a random crop of :func:`~.evaluator.clip_length` frames, and minimises the symmetric InfoNCE over
negative squared Euclidean distances. The text encoder is frozen, so every caption is encoded once
before the first step. The loop is the project's resumable :func:`~hyperlora_core.training.loop.train_loop`:
a killed run resumes from ``run_dir/last``.

Report (:func:`retrieval_metrics`), the T2M protocol via :mod:`.metrics` (``r_precision``,
``matching_score``): pairs (one caption per clip) shuffled into batches of 32, the last partial batch
dropped (T2M's loader uses ``drop_last``); in each batch the ``32 x 32`` Euclidean distances between text
and motion embeddings; top-k = the clip's own motion among the k nearest of its text; MM Dist = mean
distance of the true pairs that were used. With fewer than 32 pairs (the embedded corpus's test split has 7) one batch of all pairs
is used, the report says so, and chance is ``k / n`` instead of ``k / 32``.
"""
from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from hyperlora_core.data.humanml3d import HumanML3D
from hyperlora_core.errors import InputError
from hyperlora_core.training.loop import LoopConfig, train_loop

from ..judges.evaluator import (
    EvaluatorConfig,
    MotionTextScorer,
    TextMotionEvaluator,
    clip_length,
)
from .metrics import R_PRECISION_BATCH, matching_score, r_precision

__all__ = ["DEFAULT_STEPS", "DEFAULT_LR", "Pairs", "read_pairs", "retrieval_metrics",
           "evaluate_scorer", "train_evaluator"]

DEFAULT_STEPS = 2000
DEFAULT_LR = 1e-3  # Adam; T2M trains its matcher with 1e-4 over 300 epochs, far longer than we want
TOP_K = 3  # R-Precision top-1, top-2, top-3
_ENCODE_CHUNK = 256


@dataclass
class Pairs:
    """Captioned entries of one split: ``motions[i]`` denormalised ``(T, 263)``, ``captions[i]`` its texts."""

    names: list[str]
    motions: list[np.ndarray]
    captions: list[list[str]]

    def __len__(self) -> int:
        return len(self.names)


def read_pairs(root: str | os.PathLike, split: str) -> Pairs:
    """Every entry of ``split`` with at least one caption (whole clips and captioned segments)."""
    pairs = Pairs([], [], [])
    for entry in HumanML3D(root, split=split):
        texts = [c.text for c in entry.captions]
        if texts:
            pairs.names.append(entry.name)
            pairs.motions.append(entry.features)
            pairs.captions.append(texts)
    return pairs


def _encode_all(text_encoder: Any, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
    """Token features of ``texts`` (frozen encoder, once), cut to the longest real prompt."""
    tok, msk = [], []
    for s in range(0, len(texts), _ENCODE_CHUNK):
        t, m = text_encoder.encode(texts[s:s + _ENCODE_CHUNK])
        tok.append(t.float())
        msk.append(m.bool())
    tokens, mask = torch.cat(tok), torch.cat(msk)
    n = int(mask.sum(1).max())
    return tokens[:, :n].contiguous(), mask[:, :n].contiguous()


def retrieval_metrics(text_emb: np.ndarray, motion_emb: np.ndarray, batch_size: int = R_PRECISION_BATCH,
                      seed: int = 0) -> dict[str, Any]:
    """R-Precision top-1/2/3 and MM Dist of aligned rows (row i of both is a true pair); module docstring."""
    t = np.asarray(text_emb, dtype=np.float64)
    m = np.asarray(motion_emb, dtype=np.float64)
    n = len(t)
    if n < 2 or m.shape != t.shape:
        raise InputError("retrieval_metrics", "need aligned text and motion embeddings of at least 2 pairs",
                         expected="two [N, D] arrays with N >= 2", found=f"{t.shape} and {m.shape}")
    bs = min(batch_size, n)
    k = min(TOP_K, bs)
    # shuffled into batches (T2M's loader shuffles), then metrics' in-order batches with the remainder dropped
    order = np.random.default_rng(seed).permutation(n)
    used = n // bs * bs
    t, m = t[order[:used]], m[order[:used]]
    out: dict[str, Any] = {f"r_precision_top{i + 1}": float(v) for i, v in enumerate(r_precision(t, m, bs, k))}
    out.update(mm_dist=matching_score(t, m), n_pairs=n, pairs_used=used, batch_size=bs, n_batches=used // bs,
               chance_top3=k / bs)
    if bs < batch_size:
        out["note"] = f"only {n} pairs: one batch of {n} instead of batches of {batch_size}; not comparable " \
                      f"with R-Precision among {batch_size} (chance top-3 is {k}/{bs})"
    return out


def evaluate_scorer(scorer: MotionTextScorer, pairs: Pairs, seed: int = 0,
                    batch_size: int = R_PRECISION_BATCH) -> dict[str, Any]:
    """:func:`retrieval_metrics` of ``pairs`` with one caption per clip, drawn with ``seed`` (T2M draws one
    at random too; a seed makes the report repeatable)."""
    rng = np.random.default_rng(seed)
    texts = [caps[int(rng.integers(len(caps)))] for caps in pairs.captions]
    return retrieval_metrics(scorer.text_embeddings(texts), scorer.motion_embeddings(pairs.motions),
                             batch_size, seed)


def train_evaluator(humanml3d_dir: str | os.PathLike, cfg: EvaluatorConfig | None = None,
                    steps: int = DEFAULT_STEPS, lr: float = DEFAULT_LR, seed: int = 0,
                    run_dir: str | os.PathLike | None = None, log: Callable[[str], None] = print,
                    text_encoder: Any = None, extra_train: Pairs | None = None
                    ) -> tuple[MotionTextScorer, dict[str, Any]]:
    """Train on the ``train`` split of ``humanml3d_dir`` (plus ``extra_train``, e.g. stylized clips with their own
    captions; the feature statistics stay the split's); return the scorer and a report dict.

    ``text_encoder`` (anything with ``encode(texts) -> (tokens, mask)``, ``name`` and ``dim``) defaults to
    the project's offline MiniLM, whose config is then saved with the weights. With ``run_dir`` the
    loop checkpoints to ``run_dir/last`` (and resumes from it) and the scorer is saved as
    ``run_dir/evaluator.{safetensors,json}``; without it training runs in a temporary folder.
    The report holds the steps run, the last logged train loss and in-batch accuracy, and
    :func:`retrieval_metrics` on the train pairs and on the ``test`` split (None, with a note, when
    the directory has no usable test split).
    """
    cfg = EvaluatorConfig() if cfg is None else cfg
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise InputError("train_evaluator", "invalid argument", field="steps", expected="an int >= 1",
                         found=repr(steps))
    started = time.perf_counter()
    root = Path(humanml3d_dir)
    mean, std = HumanML3D(root, split="train").mean_std()
    train = read_pairs(root, "train")
    n_extra = len(extra_train) if extra_train is not None else 0
    if n_extra:
        train = Pairs(train.names + list(extra_train.names), train.motions + list(extra_train.motions),
                      train.captions + [list(c) for c in extra_train.captions])
    if len(train) < 2:
        raise InputError(str(root / "train.txt"), "too few captioned clips to train the evaluator",
                         expected=">= 2", found=str(len(train)))
    text_config = None
    if text_encoder is None:
        from hyperlora_core.models.text import TextEncoderConfig, load_text_encoder

        text_config = TextEncoderConfig(dim=cfg.text_dim)
        text_encoder = load_text_encoder(text_config)
    torch.manual_seed(seed)  # the initial weights, so a resumed run rebuilds the same model before loading
    model = TextMotionEvaluator(cfg)
    scorer = MotionTextScorer(model, mean, std, text_encoder, text_config=text_config)  # checks the widths

    unique = list(dict.fromkeys(t for caps in train.captions for t in caps))
    index = {t: i for i, t in enumerate(unique)}
    clip_caps = [[index[t] for t in caps] for caps in train.captions]
    tokens, mask = _encode_all(text_encoder, unique)
    normed = [((m - mean) / std).astype(np.float32) for m in train.motions]
    log(f"[evaluator] {len(train)} train pairs, {len(unique)} distinct captions, "
        f"{sum(p.numel() for p in model.parameters())} parameters")

    def step_fn(rng: np.random.Generator, step: int) -> dict[str, torch.Tensor]:
        b = min(cfg.batch_size, len(train))
        idx = rng.choice(len(train), size=b, replace=False)
        caps = torch.tensor([clip_caps[i][int(rng.integers(len(clip_caps[i])))] for i in idx])
        lengths = [clip_length(len(normed[i]), cfg.max_frames) for i in idx]
        x = torch.zeros(b, max(lengths), cfg.feature_dim)
        for row, (i, n) in enumerate(zip(idx, lengths)):
            start = int(rng.integers(len(normed[i]) - n + 1))  # random crop, as T2M's training loader
            x[row, :n] = torch.from_numpy(normed[i][start:start + n])
        motion = model.embed_motion(x, torch.tensor(lengths))
        text = model.embed_text(tokens[caps], mask[caps])
        loss = model.contrastive_loss(text, motion, caps[:, None] == caps[None, :])
        with torch.no_grad():
            d = torch.cdist(text, motion)
            acc = (d.argmin(1) == torch.arange(b)).float().mean()
        return {"loss": loss, "acc": acc}

    loop_cfg = LoopConfig(steps=steps, lr=lr, log_every=min(50, steps), save_every=min(500, steps), seed=seed)
    with tempfile.TemporaryDirectory(prefix="evaluator-") as tmp:
        out_dir = Path(run_dir) if run_dir is not None else Path(tmp)
        state = train_loop("evaluator", out_dir, {"evaluator": model}, list(model.parameters()), step_fn,
                           loop_cfg, log)
    model.eval()  # train_loop leaves modules as they were when it had nothing to do
    last = state.losses[-1] if state.losses else {}
    report: dict[str, Any] = {
        "steps": state.step, "train_loss": last.get("loss"), "train_acc": last.get("acc"),
        "train_pairs": len(train), "train": evaluate_scorer(scorer, train, seed),
        **({"extra_train_pairs": n_extra} if n_extra else {}),
    }
    test = read_pairs(root, "test") if (root / "test.txt").is_file() else Pairs([], [], [])
    if len(test) >= 2:
        report["test"] = evaluate_scorer(scorer, test, seed)
    else:
        report["test"] = None
        report["test_note"] = f"no usable test split in {root} ({len(test)} captioned pairs); metrics skipped"
    if run_dir is not None:
        report["sha256"] = scorer.save(run_dir)
        report["saved_to"] = str(Path(run_dir) / "evaluator.safetensors")
    report["seconds"] = time.perf_counter() - started
    return scorer, report
