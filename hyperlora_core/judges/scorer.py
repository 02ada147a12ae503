"""Per-clip scores of the evaluation's two judges, for the pipeline's shards (docs/design.md §6, one clip at a time).

The style classifier behind SRA gives a generated clip's top-1 style and the probability it gives
the style of the clip's reference; the text–motion evaluator behind R-Precision / MM Dist gives the
Euclidean distance between the clip's and its prompt's embeddings (the matching score of one pair).
Dataset builders filter on these (e.g. keep clips whose reference style wins); the run-level
metrics of :mod:`.protocol` still need the whole set.

A scorer directory holds ``style_classifier.{json,safetensors}`` (:func:`.classifier.save_classifier`)
and ``evaluator.{json,safetensors}`` (:meth:`.evaluator.MotionTextScorer.save`), as ``hyperlora eval``
writes under ``<out>/models``; the shipped one is ``hyperlora_core/weights/scorers`` (trained by
``python jobs/train_scorers.py``).
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import InputError
from ..models.tensor_file import read_json
from .classifier import TrainedStyleClassifier, load_classifier
from .classifier import CLASSIFIER_NAME
from .evaluator import MotionTextScorer

__all__ = ["ClipScorer", "EVALUATOR_NAME", "SHIPPED_SCORERS", "resolve_scorers"]

EVALUATOR_NAME = "evaluator"
SHIPPED_SCORERS = Path(__file__).resolve().parents[1] / "weights" / "scorers"
EMBEDDED, NONE = "embedded", "none"


def resolve_scorers(value: str | None) -> Path | None:
    """The scorer directory a job setting names: ``"embedded"`` → the shipped one, ``"none"``/None → no
    scorers, anything else → that directory."""
    if value is None or value == NONE:
        return None
    return SHIPPED_SCORERS if value == EMBEDDED else Path(value)


def weights_hash(directory: Path, name: str) -> str:
    """The sha256 a judge's JSON records for its weights (``<directory>/<name>.json``)."""
    return str(read_json(directory / f"{name}.json", f"unreadable {name} JSON").get("sha256"))


@dataclass
class ClipScorer:
    """The two judges and one hash naming both (recorded in every row they score)."""

    classifier: TrainedStyleClassifier
    text: MotionTextScorer
    content_hash: str
    source: str

    @classmethod
    def load(cls, directory: str | os.PathLike, text_encoder: Any = None) -> "ClipScorer":
        """Read a scorer directory; both models are hash-checked on load.

        ``text_encoder`` (e.g. the model bundle's) is reused when it is the encoder the evaluator was
        trained with, so a worker does not hold two copies; otherwise the recorded one is loaded.
        """
        d = Path(directory)
        missing = [f"{n}.json" for n in (CLASSIFIER_NAME, EVALUATOR_NAME) if not (d / f"{n}.json").is_file()]
        if missing:
            raise InputError(str(d), "not a scorer directory",
                             expected=f"{CLASSIFIER_NAME}.json/.safetensors and {EVALUATOR_NAME}.json/.safetensors "
                                      "(written by hyperlora eval under <out>/models, or jobs/train_scorers.py)",
                             found=f"no {', '.join(missing)}")
        classifier = load_classifier(d, CLASSIFIER_NAME)
        try:
            text = MotionTextScorer.load(d, EVALUATOR_NAME, text_encoder=text_encoder)
        except InputError as err:
            if text_encoder is None or err.field != "text_encoder.name":
                raise
            text = MotionTextScorer.load(d, EVALUATOR_NAME)
        digest = hashlib.sha256()
        for name in (CLASSIFIER_NAME, EVALUATOR_NAME):
            digest.update(weights_hash(d, name).encode())
        return cls(classifier, text, digest.hexdigest(), str(d))

    def score(self, features: Sequence[np.ndarray], prompts: Sequence[str],
              ref_labels: Sequence[str | None]) -> list[dict[str, Any]]:
        """One dict of the shard's scorer columns per clip.

        ``features`` are denormalised ``(T, 263)`` clips; a prompt of ``""`` has no text distance and a
        label the classifier does not know (or None) no reference probability.
        """
        n = len(features)
        if not (len(prompts) == n == len(ref_labels)):
            raise InputError("ClipScorer.score", "one prompt and one label per clip", expected=str(n),
                             found=f"{len(prompts)} prompts, {len(ref_labels)} labels")
        if n == 0:
            return []
        probs = self.classifier.predict(features)
        index = {c: i for i, c in enumerate(self.classifier.classes)}
        top = probs.argmax(axis=1)
        distances = np.full(n, np.nan, dtype=np.float32)
        with_text = [i for i, p in enumerate(prompts) if p]
        if with_text:
            motion = self.text.motion_embeddings([features[i] for i in with_text])
            text = self.text.text_embeddings([prompts[i] for i in with_text])
            distances[with_text] = np.linalg.norm(motion - text, axis=1)
        rows = []
        for i in range(n):
            label = ref_labels[i]
            ref = index.get(label) if label is not None else None
            rows.append({
                "style_pred_label": self.classifier.classes[int(top[i])],
                "style_pred_prob": float(probs[i, top[i]]),
                "style_ref_prob": None if ref is None else float(probs[i, ref]),
                "text_match_distance": None if np.isnan(distances[i]) else float(distances[i]),
                "scorer_hash": self.content_hash,
            })
        return rows
