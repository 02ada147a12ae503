"""Per-clip scores: the style classifier's top-1 and reference probability, the text-match distance."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.judges.scorer import SHIPPED_SCORERS, ClipScorer, resolve_scorers


def _clips(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(int(rng.integers(40, 120)), 263)).astype(np.float32) for _ in range(n)]


@pytest.fixture(scope="module")
def scorer(tiny_scorers):
    return ClipScorer.load(tiny_scorers)


def test_each_clip_gets_its_top1_style_and_the_reference_styles_probability(scorer):
    clips = _clips(3)
    labels = ["Zombie", "NotAStyle", None]
    rows = scorer.score(clips, ["a person walks", "a person jumps", "a person waves"], labels)
    probs = scorer.classifier.predict(clips)
    classes = scorer.classifier.classes
    for i, row in enumerate(rows):
        assert row["style_pred_label"] == classes[int(probs[i].argmax())]
        assert row["style_pred_prob"] == pytest.approx(float(probs[i].max()), abs=1e-6)
        assert row["scorer_hash"] == scorer.content_hash
    assert rows[0]["style_ref_prob"] == pytest.approx(float(probs[0, classes.index("Zombie")]), abs=1e-6)
    assert rows[1]["style_ref_prob"] is None  # a label the classifier does not know has no probability
    assert rows[2]["style_ref_prob"] is None


def test_the_text_distance_is_that_of_the_evaluators_embeddings_and_absent_without_a_prompt(scorer):
    clips = _clips(2, seed=1)
    rows = scorer.score(clips, ["a person kicks", ""], [None, None])
    m = scorer.text.motion_embeddings(clips[:1])
    t = scorer.text.text_embeddings(["a person kicks"])
    assert rows[0]["text_match_distance"] == pytest.approx(float(np.linalg.norm(m - t)), abs=1e-5)
    assert rows[1]["text_match_distance"] is None


def test_a_clips_scores_do_not_depend_on_what_it_is_scored_with(scorer):
    clips = _clips(4, seed=2)
    prompts = ["walk", "run", "jump", "sit"]
    alone = scorer.score(clips[2:3], prompts[2:3], ["Robot"])[0]
    together = scorer.score(clips, prompts, ["Robot"] * 4)[2]
    for key in ("style_pred_prob", "style_ref_prob", "text_match_distance"):
        assert alone[key] == pytest.approx(together[key], abs=1e-5)
    assert alone["style_pred_label"] == together["style_pred_label"]


def test_a_scorer_whose_recorded_hash_does_not_match_its_weights_is_refused(tiny_scorers, tmp_path):
    copy = tmp_path / "scorers"
    shutil.copytree(tiny_scorers, copy)
    meta = json.loads((copy / "evaluator.json").read_text())
    meta["sha256"] = "0" * 64
    (copy / "evaluator.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="evaluator"):
        ClipScorer.load(copy)


def test_a_directory_without_both_models_is_refused_naming_what_is_missing(tiny_scorers, tmp_path):
    copy = tmp_path / "half"
    shutil.copytree(tiny_scorers, copy)
    (copy / "evaluator.json").unlink()
    with pytest.raises(InputError, match="evaluator.json"):
        ClipScorer.load(copy)


def test_one_prompt_and_label_per_clip(scorer):
    with pytest.raises(InputError, match="one prompt and one label per clip"):
        scorer.score(_clips(2), ["a"], [None, None])


def test_job_settings_name_the_shipped_scorers_a_directory_or_none(tmp_path):
    assert resolve_scorers("embedded") == SHIPPED_SCORERS
    assert resolve_scorers("none") is None and resolve_scorers(None) is None
    assert resolve_scorers(str(tmp_path)) == tmp_path


def test_the_shipped_scorers_load_and_know_every_corpus_style():
    from hyperlora_core.data.corpus import STYLE_NAMES

    scorer = ClipScorer.load(SHIPPED_SCORERS)
    assert sorted(scorer.classifier.classes) == sorted(STYLE_NAMES)
    report = json.loads((SHIPPED_SCORERS / "scorers_report.json").read_text())
    assert report["scorer_hash"] == scorer.content_hash
