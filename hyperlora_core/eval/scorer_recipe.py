"""The recipe of the shipped per-clip scorers (``hyperlora_core/weights/scorers``): sizes and steps.

The pipeline fills the scorer columns of every shard (:mod:`.clip_scores`) by default, so the judges
ship with the package like the embedded model bundle. The classifier is SMooDi's architecture at a
compact size (width 128, 4 layers, ff 512; the full SMooDi size is 19.8 MB of float32, this one about
3 MB) trained on every style of the embedded corpus; the text–motion evaluator is
:class:`~.evaluator.EvaluatorConfig`'s embedded default. ``python jobs/train_scorers.py`` reruns it.
The evaluation protocol (``hyperlora eval``) trains its own full-size judges under ``<out>/models``.
"""
from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..fileio import write_text
from ..judges.classifier import StyleClassifierConfig
from .classifier_train import CLASSIFIER_NAME, train_style_classifier
from ..judges.scorer import EVALUATOR_NAME, ClipScorer
from ..judges.evaluator import EvaluatorConfig
from .evaluator_train import train_evaluator


@dataclass(frozen=True)
class ScorerRecipe:
    classifier: StyleClassifierConfig = field(default_factory=lambda: StyleClassifierConfig(
        num_classes=27, width=128, n_layers=4, n_heads=4, ff_dim=512))
    classifier_steps: int = 300
    classifier_lr: float = 5e-4
    evaluator: EvaluatorConfig = field(default_factory=EvaluatorConfig)
    evaluator_steps: int = 1000
    seed: int = 0

    def scaled(self, factor: float) -> "ScorerRecipe":
        """Fewer steps (tests, smoke runs)."""
        from dataclasses import replace

        return replace(self, classifier_steps=max(1, round(self.classifier_steps * factor)),
                       evaluator_steps=max(1, round(self.evaluator_steps * factor)))


SCORERS = ScorerRecipe()

_FILES = (f"{CLASSIFIER_NAME}.json", f"{CLASSIFIER_NAME}.safetensors", f"{CLASSIFIER_NAME}_report.json",
          f"{EVALUATOR_NAME}.json", f"{EVALUATOR_NAME}.safetensors", f"{EVALUATOR_NAME}_report.json")


def train_scorers(recipe: ScorerRecipe, corpus: Path, runs: Path, out: Path,
                  log: Callable[[str], None] = print) -> dict:
    """Train both judges on ``corpus`` (resuming under ``runs``), copy their files to ``out`` and return
    (and write as ``out/scorers_report.json``) their own held-out accuracy and retrieval numbers."""
    started = time.perf_counter()
    _, clf_report = train_style_classifier(corpus / "100style", recipe.classifier, recipe.classifier_steps,
                                           recipe.classifier_lr, recipe.seed, runs / "classifier", log=log)
    _, ev_report = train_evaluator(corpus / "humanml3d", recipe.evaluator, steps=recipe.evaluator_steps,
                                   seed=recipe.seed, run_dir=runs / "evaluator", log=log)
    write_text(runs / "evaluator" / f"{EVALUATOR_NAME}_report.json", json.dumps(ev_report, indent=1, default=float))
    out.mkdir(parents=True, exist_ok=True)
    for name in _FILES:
        src = runs / ("classifier" if name.startswith(CLASSIFIER_NAME) else "evaluator") / name
        shutil.copyfile(src, out / name)
    scorer = ClipScorer.load(out)
    report = {
        "scorer_hash": scorer.content_hash,
        "seconds": round(time.perf_counter() - started, 1),
        "classifier": {k: clf_report.get(k) for k in ("steps", "train_acc", "heldout_top1", "heldout_top3",
                                                      "heldout_clip_top1", "n_train", "n_heldout", "seconds")},
        "evaluator": {"steps": ev_report.get("steps"), "test": ev_report.get("test"),
                      "seconds": ev_report.get("seconds")},
    }
    write_text(out / "scorers_report.json", json.dumps(report, indent=1, default=float) + "\n")
    return report
