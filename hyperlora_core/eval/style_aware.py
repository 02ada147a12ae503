"""The style-aware text–motion evaluator: the corpus's evaluator trained also on the seen styles performing gestures,
each clip under its own captions, so that its R-Precision reads a clip's content and not its style.

The shipped evaluator has seen Neutral motion only and scores real styled gestures at 0.54× the R-Precision of
Neutral ones (:mod:`.ceiling`). This one is trained the same way with those clips added (other clips than the
ceiling's: another seed), and the evaluation reports its R-Precision beside the shipped one's
(docs/design.md §6, "The judges' ceiling").
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

from ..data.corpus.style_contents import write_style_contents
from ..fileio import read_json, write_text
from ..judges.evaluator import EvaluatorConfig, MotionTextScorer
from ..motion.skeleton import MAX_FRAMES
from .ceiling import style_content_pairs
from .evaluator_train import Pairs, train_evaluator

NAME = "evaluator_style_aware"
TRAIN_SEED = 1  # the ceiling scores the seed-0 clips; this evaluator trains on others
PER_STYLE = 32


def captioned_pairs(folder: str | Path, max_frames: int = MAX_FRAMES) -> Pairs:
    """Every clip of a style-contents folder with all its captions, cut to ``max_frames``, as evaluator training pairs."""
    pairs = style_content_pairs(folder)
    return Pairs(pairs.names, [m[:max_frames] for m in pairs.motions], pairs.captions)


def style_aware_scorer(humanml3d_dir: str | Path, models: str | Path, steps: int, seed: int = 0, small: bool = False,
                       log: Callable[[str], None] = print) -> tuple[MotionTextScorer, dict[str, Any]]:
    """Load ``models/evaluator_style_aware``, or train it there first (the gesture clips written beside it)."""
    run = Path(models) / NAME
    if (run / "evaluator.json").is_file():
        return MotionTextScorer.load(run), read_json(run / "evaluator_report.json", what="a training report") or {}
    folder = run / "style_contents"
    write_style_contents(folder, per_style=PER_STYLE, seed=TRAIN_SEED)
    extra = captioned_pairs(folder)
    cfg = EvaluatorConfig(width=64, embed_dim=64, dropout=0.0) if small else EvaluatorConfig()
    log(f"training the style-aware text-motion evaluator ({steps} steps, + {len(extra)} styled gesture clips) into {run}")
    scorer, report = train_evaluator(humanml3d_dir, cfg, steps=steps, seed=seed, run_dir=run, log=log, extra_train=extra)
    report["style_contents"] = {"per_style": PER_STYLE, "seed": TRAIN_SEED, "clips": len(extra)}
    write_text(run / "evaluator_report.json", json.dumps(report, indent=1, default=float))
    return scorer, report
