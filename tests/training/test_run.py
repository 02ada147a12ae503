"""The training report's style strip: drawn at the shipped sampler (fit + stylized CFG), re-renderable alone."""
from __future__ import annotations

import json

import numpy as np

from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.training.recipe import EMBEDDED
from hyperlora_core.training.run import STRIP_SAMPLER, add_prototypes, restrip, strip_sampler
from hyperlora_core.weights import embedded_sampler


def test_the_strip_samples_as_the_embedded_bundle_ships():
    shipped = embedded_sampler()
    assert STRIP_SAMPLER.steps == 50
    for field in ("w_text", "w_style", "style_cfg", "w_text_stylized", "reference_fit_steps",
                  "reference_fit_prompt", "foot_lambda", "guidance_lambda", "guidance_space"):
        assert getattr(STRIP_SAMPLER, field) == getattr(shipped, field), field
    assert STRIP_SAMPLER.style_cfg == "stylized" and STRIP_SAMPLER.reference_fit_steps > 0


def test_a_scaled_run_scales_the_strips_reference_fit_and_nothing_else():
    quick = strip_sampler(0.002)
    assert quick.reference_fit_steps == 1
    assert strip_sampler(0.5).reference_fit_steps == STRIP_SAMPLER.reference_fit_steps // 2
    assert strip_sampler(1.0) == STRIP_SAMPLER
    assert quick.style_cfg == STRIP_SAMPLER.style_cfg and quick.steps == STRIP_SAMPLER.steps


def test_restrip_redraws_a_saved_bundles_strip_and_keeps_its_weights_and_report(tmp_path, bundle, tiny_corpus,
                                                                                 monkeypatch):
    from hyperlora_core.training.prototypes import training_style_prototypes

    # the strip samples at the shipped defaults, whose reference-fit gate reads the prototypes training writes
    monkeypatch.setattr(bundle, "style_prototypes",
                        training_style_prototypes(bundle.eval(), tiny_corpus / "100style"), raising=False)
    bundle.save(tmp_path / "b")
    before = ModelBundle.load(tmp_path / "b").content_hash()
    (tmp_path / "b" / "training_report.json").write_text(json.dumps({"recipe": "tiny", "style_strip": {"old": 1}}))
    lines = []
    entry = restrip(tmp_path / "b", tiny_corpus, log=lines.append)
    report = json.loads((tmp_path / "b" / "training_report.json").read_text())
    assert report["recipe"] == "tiny" and report["style_strip"] == entry and "old" not in entry
    assert entry["sampler"]["reference_fit_steps"] == STRIP_SAMPLER.reference_fit_steps
    assert entry["sampler"]["style_cfg"] == "stylized"
    assert entry["rows"][0] == "no style" and len(entry["rows"]) > 1
    # each styled row names its defining statistic, measured on the generated, the reference and the text-only clip
    from hyperlora_core.motion.style_stats import STYLE_STATISTIC

    stats = entry["style_statistics"]
    assert set(stats) == {s for s in entry["rows"][1:] if s in STYLE_STATISTIC} and stats
    for style, s in stats.items():
        assert s["statistic"] == STYLE_STATISTIC[style]
        assert all(np.isfinite(s[k]) for k in ("generated", "reference", "text_only"))
    assert (tmp_path / "b" / "style_strip.png").stat().st_size > 0
    assert ModelBundle.load(tmp_path / "b").content_hash() == before
    assert "re-rendered" in lines[-1]


def test_add_prototypes_completes_a_saved_bundle_keeping_its_weights_and_recording_the_new_hash(tmp_path, bundle,
                                                                                               tiny_corpus):
    bundle.save(tmp_path / "b")
    before = {p.name: p.read_bytes() for p in (tmp_path / "b").glob("*.safetensors")}
    old = ModelBundle.load(tmp_path / "b").content_hash()
    (tmp_path / "b" / "training_report.json").write_text(json.dumps({"recipe": "tiny", "content_hash": old}))
    lines = []
    out = add_prototypes(tmp_path / "b", tiny_corpus, EMBEDDED, log=lines.append)
    back = ModelBundle.load(tmp_path / "b")
    assert out["content_hash_before"] == old and out["content_hash"] == back.content_hash() != old
    assert back.style_prototypes is not None and out["styles"] == len(back.style_prototypes.names)
    assert {p.name: p.read_bytes() for p in (tmp_path / "b").glob("*.safetensors") if p.name in before} == before
    report = json.loads((tmp_path / "b" / "training_report.json").read_text())
    assert report["content_hash"] == back.content_hash() and report["style_prototypes"]["added_to"] == old
    assert "style prototypes added" in lines[-1]


def test_restrip_of_a_bundle_without_prototypes_is_refused_naming_the_gate_and_the_fix(tmp_path, bundle, tiny_corpus,
                                                                                         monkeypatch):
    import pytest

    from hyperlora_core.errors import InputError

    monkeypatch.setattr(bundle, "style_prototypes", None, raising=False)
    bundle.save(tmp_path / "b")
    with pytest.raises(InputError, match="reference_fit_gate") as exc:
        restrip(tmp_path / "b", tiny_corpus, log=lambda _: None)
    assert "--prototypes-only" in str(exc.value)
