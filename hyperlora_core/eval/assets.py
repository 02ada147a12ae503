"""What the evaluation scores with: the style classifier, the text–motion evaluator, the real test clips.

Both models are trained on the embedded corpus the first time and kept under ``<out>/models`` (a rerun
loads them), or the shipped scorers are copied there (``--judges shipped``). A judge kept there is loaded only
if it is what the run asks for: trained for the asked steps, or, under ``--judges shipped``, any judge (the
shipped one or the user's own). Every report records which judges scored it (:func:`judge_identity`).
``small=True`` picks tiny configs for tests.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..data import HumanML3D
from ..errors import InputError
from ..fileio import read_json, write_text
from ..motion.skeleton import MAX_FRAMES
from ..judges.classifier import StyleClassifierConfig, TrainedStyleClassifier, load_classifier
from .classifier_train import CLASSIFIER_NAME, train_style_classifier
from ..judges.evaluator import EvaluatorConfig, MotionTextScorer
from .evaluator_train import train_evaluator


@dataclass(frozen=True)
class AssetSettings:
    classifier_steps: int = 1500
    evaluator_steps: int = 2000
    small: bool = False  # tiny configs (tests)
    seed: int = 0
    judges: str = "train"  # "shipped": the judges under <out>/models are taken as they are (seed_shipped_judges)


@dataclass
class EvalAssets:
    classifier: TrainedStyleClassifier
    classifier_report: dict
    scorer: MotionTextScorer
    evaluator_report: dict
    real_features: list[np.ndarray]
    real_texts: list[str]
    real_ids: list[str]
    judges: dict | None = None  # judge_identity of each, for the report


def judge_identity(run: Path, name: str, report: dict, asked_steps: int, s: AssetSettings) -> dict:
    """Which judge ``run`` holds: the shipped one or one trained here, its steps and weights hash.

    Under ``judges="train"`` a kept judge trained for other steps than asked is refused, naming both: scores
    from a 300-step classifier must not pass for a 1,500-step one's."""
    from ..judges.scorer import SHIPPED_SCORERS, weights_hash

    own = weights_hash(run, name)
    shipped = own == weights_hash(SHIPPED_SCORERS, name)
    steps = report.get("steps")
    if s.judges == "train" and steps is not None and int(steps) != int(asked_steps):
        hint = " (the shipped judge: --judges shipped scores with it)" if shipped else ""
        raise InputError(str(run / f"{name}_report.json"), f"the {name} judge kept under {run} was trained for "
                         "other steps than this run asks for; pass its steps, or remove the folder to train one",
                         field="steps", expected=f"{asked_steps}", found=f"{steps}{hint}")
    return {"source": "shipped" if shipped else "trained", "steps": steps, "sha256": own}


def _json(path: Path) -> dict:
    return read_json(path, what="a training report") or {}


def style_classifier(style_dir: Path, models: Path, s: AssetSettings, log: Callable[[str], None]):
    run = models / "classifier"
    if (run / f"{CLASSIFIER_NAME}.json").is_file():
        return load_classifier(run), _json(run / f"{CLASSIFIER_NAME}_report.json")
    n = 27  # replaced by the number of styles found
    # Short windows keep the tiny test config fast; the real one sees HumanML3D's 40-196 frames.
    cfg = dataclasses.replace(StyleClassifierConfig.small(n), max_frames=64) if s.small else \
        StyleClassifierConfig(num_classes=n)
    log(f"training the style classifier ({s.classifier_steps} steps) into {run}")
    return train_style_classifier(style_dir, cfg, s.classifier_steps, 1e-3 if s.small else 2e-4, s.seed, run, log=log)


def text_motion_scorer(humanml3d_dir: Path, models: Path, s: AssetSettings, log: Callable[[str], None]):
    run = models / "evaluator"
    if (run / "evaluator.json").is_file():
        return MotionTextScorer.load(run), _json(run / "evaluator_report.json")
    cfg = EvaluatorConfig(width=64, embed_dim=64, dropout=0.0) if s.small else EvaluatorConfig()
    log(f"training the text-motion evaluator ({s.evaluator_steps} steps) into {run}")
    scorer, report = train_evaluator(humanml3d_dir, cfg, steps=s.evaluator_steps, seed=s.seed, run_dir=run, log=log)
    write_text(run / "evaluator_report.json", json.dumps(report, indent=1, default=float))
    return scorer, report


def seed_shipped_judges(models: Path, log: Callable[[str], None] = print) -> list[str]:
    """Copy the shipped judges (``hyperlora_core/weights/scorers``, jobs/train_scorers.py) into ``models`` where
    no judge of that kind is there yet, so the evaluation loads them instead of training its own; returns the
    kinds copied. A judge already under ``models`` is kept."""
    import shutil

    from ..judges.scorer import SHIPPED_SCORERS

    copied = []
    for kind, name in (("classifier", CLASSIFIER_NAME), ("evaluator", "evaluator")):
        run = Path(models) / kind
        if (run / f"{name}.json").is_file():
            continue
        run.mkdir(parents=True, exist_ok=True)
        for suffix in (".safetensors", "_report.json", ".json"):  # the JSON last: it marks the judge as present
            shutil.copyfile(SHIPPED_SCORERS / f"{name}{suffix}", run / f"{name}{suffix}")
        copied.append(kind)
        log(f"judges: the shipped {kind} copied into {run}")
    return copied


def real_test_clips(humanml3d_dir: Path) -> tuple[list[np.ndarray], list[str], list[str]]:
    """Every whole clip of the test split (≤196 frames) with its first caption: the FID reference set."""
    feats, texts, ids = [], [], []
    for entry in HumanML3D(humanml3d_dir, split="test"):
        if entry.name != entry.clip_id:
            continue
        feats.append(entry.features[:MAX_FRAMES])
        texts.append(entry.captions[0].text)
        ids.append(entry.name)
    return feats, texts, ids


def load_assets(corpus: Path, models: Path, s: AssetSettings, log: Callable[[str], None] = print) -> EvalAssets:
    clf, clf_report = style_classifier(corpus / "100style", models, s, log)
    # checked before the evaluator trains, so a refused classifier costs no training
    judges = {"classifier": judge_identity(models / "classifier", CLASSIFIER_NAME, clf_report, s.classifier_steps, s)}
    scorer, ev_report = text_motion_scorer(corpus / "humanml3d", models, s, log)
    judges["evaluator"] = judge_identity(models / "evaluator", "evaluator", ev_report, s.evaluator_steps, s)
    feats, texts, ids = real_test_clips(corpus / "humanml3d")
    return EvalAssets(clf, clf_report, scorer, ev_report, feats, texts, ids, judges)
