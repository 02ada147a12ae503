"""The evaluation's judges can be the shipped scorers: copied into OUT/models once, loaded there, never trained."""
from __future__ import annotations

import json

import pytest

import hyperlora_core.eval.assets as assets
from hyperlora_core.judges.scorer import SHIPPED_SCORERS


def test_the_shipped_judges_are_copied_once_and_then_loaded_without_training(tmp_path, tiny_corpus, monkeypatch):
    models = tmp_path / "models"
    assert sorted(assets.seed_shipped_judges(models, log=lambda _: None)) == ["classifier", "evaluator"]
    for name in ("style_classifier.safetensors", "style_classifier.json"):
        assert (models / "classifier" / name).read_bytes() == (SHIPPED_SCORERS / name).read_bytes()
    monkeypatch.setattr(assets, "train_style_classifier", lambda *a, **k: pytest.fail("trained a classifier"))
    monkeypatch.setattr(assets, "train_evaluator", lambda *a, **k: pytest.fail("trained an evaluator"))
    loaded = assets.load_assets(tiny_corpus, models, assets.AssetSettings(), log=lambda _: None)
    shipped = json.loads((SHIPPED_SCORERS / "style_classifier_report.json").read_text())
    assert loaded.classifier_report["heldout_top1"] == shipped["heldout_top1"]
    assert assets.seed_shipped_judges(models, log=lambda _: None) == []  # what is there is kept


def test_a_judge_already_there_is_kept_and_only_the_missing_one_is_copied(tmp_path):
    models = tmp_path / "models"
    (models / "classifier").mkdir(parents=True)
    (models / "classifier" / "style_classifier.json").write_text("{}")
    assert assets.seed_shipped_judges(models, log=lambda _: None) == ["evaluator"]
    assert (models / "classifier" / "style_classifier.json").read_text() == "{}"
