"""The linear-f_ψ probe: an adapter that does nothing moves no x̂0 under either update, and on the styles it is
fitted on, the linear map gives f_ψ's own update back (so the two columns differ only where f_ψ generalises)."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.data import Style100
from hyperlora_core.eval.film_probe import film_probe_markdown, linear_film_probe
from hyperlora_core.eval.ladder import corpus_style_clips
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig

ALL_CONTENTS = ("FW", "BW", "FR", "BR", "SW", "SR", "ID", "TR1")


def _probe(tiny_corpus, bundle, **kw):
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched", "LeanLeft"], ALL_CONTENTS)
    refs: dict = {}
    for clip in Style100(tiny_corpus / "100style"):
        refs.setdefault(clip.style, []).append(clip.features)
    return linear_film_probe(bundle, styles, neutral, refs, ["LeanLeft"], t=800, clips=2, frames=40,
                             log=lambda m: None, **kw)


def test_an_adapter_that_does_nothing_moves_no_x0_under_either_update(tiny_corpus):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()  # B(s) = 0: Δ = 0 for every s
    report = _probe(tiny_corpus, bundle)
    assert [r["style"] for r in report["rows"]] == ["Crouched", "LeanLeft"] and report["rows"][1]["held_out"]
    for row in report["rows"]:
        # film=None and base + a zero update are the same FiLM, computed by two paths (float rounding only)
        assert row["ratio"]["f_psi"] == pytest.approx(row["ratio"]["none"], abs=1e-5)
        assert row["ratio"]["linear"] == pytest.approx(row["ratio"]["none"], abs=1e-5)
    assert "| LeanLeft (held out) | trunk_lean |" in film_probe_markdown(report)


def test_on_a_fitted_style_the_linear_map_gives_f_psis_update_back(tiny_corpus):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for net in bundle.hyperlora.nets:  # a working, non-linear f_ψ: B(s) no longer zero
            last = net.head_B[-1]
            last.weight.copy_(torch.randn(last.weight.shape, generator=gen) * 0.5)
    fitted = _probe(tiny_corpus, bundle, ridge=1e-10)["rows"][0]
    assert fitted["style"] == "Crouched" and not fitted["held_out"]
    assert fitted["ratio"]["f_psi"] != pytest.approx(fitted["ratio"]["none"], abs=1e-3)
    assert fitted["ratio"]["linear"] == pytest.approx(fitted["ratio"]["f_psi"], abs=1e-2)
