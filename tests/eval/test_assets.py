"""The evaluation's judges can be the shipped scorers: copied into OUT/models once, loaded there, never trained.
A judge kept under OUT/models is loaded only if it is what the run asks for, and the run records which it was."""
from __future__ import annotations

import json

import pytest

import hyperlora_core.eval.assets as assets
from hyperlora_core.errors import InputError
from hyperlora_core.judges.scorer import SHIPPED_SCORERS


def _no_training(monkeypatch):
    monkeypatch.setattr(assets, "train_style_classifier", lambda *a, **k: pytest.fail("trained a classifier"))
    monkeypatch.setattr(assets, "train_evaluator", lambda *a, **k: pytest.fail("trained an evaluator"))


def test_the_shipped_judges_are_copied_once_and_then_loaded_without_training(tmp_path, tiny_corpus, monkeypatch):
    models = tmp_path / "models"
    assert sorted(assets.seed_shipped_judges(models, log=lambda _: None)) == ["classifier", "evaluator"]
    for name in ("style_classifier.safetensors", "style_classifier.json"):
        assert (models / "classifier" / name).read_bytes() == (SHIPPED_SCORERS / name).read_bytes()
    _no_training(monkeypatch)
    loaded = assets.load_assets(tiny_corpus, models, assets.AssetSettings(judges="shipped"), log=lambda _: None)
    shipped = json.loads((SHIPPED_SCORERS / "style_classifier_report.json").read_text())
    assert loaded.classifier_report["heldout_top1"] == shipped["heldout_top1"]
    sha = json.loads((SHIPPED_SCORERS / "style_classifier.json").read_text())["sha256"]
    assert loaded.judges["classifier"] == {"source": "shipped", "steps": shipped["steps"], "sha256": sha}
    assert loaded.judges["evaluator"]["source"] == "shipped"
    assert assets.seed_shipped_judges(models, log=lambda _: None) == []  # what is there is kept


def test_a_judge_already_there_is_kept_and_only_the_missing_one_is_copied(tmp_path):
    models = tmp_path / "models"
    (models / "classifier").mkdir(parents=True)
    (models / "classifier" / "style_classifier.json").write_text("{}")
    assert assets.seed_shipped_judges(models, log=lambda _: None) == ["evaluator"]
    assert (models / "classifier" / "style_classifier.json").read_text() == "{}"


def test_a_kept_judge_trained_for_other_steps_is_refused_before_anything_trains(tmp_path, tiny_corpus, monkeypatch):
    models = tmp_path / "models"
    assets.seed_shipped_judges(models, log=lambda _: None)
    _no_training(monkeypatch)
    shipped_steps = json.loads((SHIPPED_SCORERS / "style_classifier_report.json").read_text())["steps"]
    with pytest.raises(InputError) as err:
        assets.load_assets(tiny_corpus, models, assets.AssetSettings(classifier_steps=shipped_steps + 1),
                           log=lambda _: None)
    e = err.value
    assert e.source == str(models / "classifier" / "style_classifier_report.json") and e.field == "steps"
    assert e.expected == str(shipped_steps + 1) and e.found.startswith(str(shipped_steps))
    assert "--judges shipped" in e.found  # it is the shipped judge, and the message says how to use it


def test_a_kept_judge_at_the_asked_steps_is_loaded_and_named_for_what_it_is(tmp_path, tiny_corpus, monkeypatch):
    models = tmp_path / "models"
    assets.seed_shipped_judges(models, log=lambda _: None)
    _no_training(monkeypatch)
    steps = {k: json.loads((SHIPPED_SCORERS / f"{n}_report.json").read_text())["steps"]
             for k, n in (("classifier", "style_classifier"), ("evaluator", "evaluator"))}
    loaded = assets.load_assets(tiny_corpus, models, assets.AssetSettings(steps["classifier"], steps["evaluator"]),
                                log=lambda _: None)  # --judges train, at the steps the kept judges were trained for
    own = json.loads((models / "evaluator" / "evaluator.json").read_text())
    assert loaded.judges["evaluator"] == {"source": "shipped", "steps": steps["evaluator"], "sha256": own["sha256"]}
    # weights of any other hash are a judge trained here, whatever its steps
    (models / "evaluator" / "evaluator.json").write_text(json.dumps({**own, "sha256": "0" * 64}))
    assert assets.judge_identity(models / "evaluator", "evaluator", {"steps": 7}, 7,
                                 assets.AssetSettings())["source"] == "trained"
