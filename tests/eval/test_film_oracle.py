"""The FiLM oracle on an adapter that does nothing (B(s) = 0 for every s): no embedding can move the x̂0 through
f_ψ, while free factors, which may leave zero, do. Too few clips are refused naming what was found."""
from __future__ import annotations

import pytest

from hyperlora_core.data import Style100
import torch

from hyperlora_core.diffusion import SamplerConfig
from hyperlora_core.diffusion.generate import encode_style_refs
from hyperlora_core.eval.film_oracle import OracleConfig, film_oracle, film_oracle_markdown
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig


def _clips(tiny_corpus, style):
    return [(c.features, c.content) for c in Style100(tiny_corpus / "100style") if c.style == style]


def test_a_zero_adapter_is_out_of_reach_of_every_embedding_but_not_of_free_factors(tiny_corpus):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    crouched, neutral = _clips(tiny_corpus, "Crouched"), _clips(tiny_corpus, "Neutral")
    report = film_oracle(bundle, "Crouched", crouched[:1], crouched[:2], neutral[:2],
                         OracleConfig(steps=3, batch=1, frames=40, lr_factors=1e-1, reference_fit_steps=3),
                         log=lambda m: None, sampler=SamplerConfig(steps=2, w_text=3.0, w_style=2.0,
                                                                   style_guidance=False, reference_fit_lr=1e-1))
    q = report["ratio"]
    assert q["f_psi"] == pytest.approx(q["none"], abs=1e-5)
    assert q["embedding"] == pytest.approx(q["none"], abs=1e-5)
    assert q["factors"] != pytest.approx(q["none"], abs=1e-4)
    assert report["statistic"] == "pelvis_height" and report["fit_clips"] == 1
    assert "| free factors A, B |" in film_oracle_markdown(report)
    # sampled: f_ψ's zero update leaves every clip as the unstylized one; the free factors move them
    assert report["sampled"]["f_psi"] == pytest.approx(0.0, abs=1e-5)
    assert report["sampled"]["factors"] != pytest.approx(0.0, abs=1e-4)
    assert "| sampled: free factors A, B |" in film_oracle_markdown(report)
    # and the sampler's own reference fit, which starts from f_ψ's zero update, leaves it too
    assert report["sampled"]["reference_fit"] != pytest.approx(0.0, abs=1e-4)
    assert "fitted to each walk's reference alone (sampler.reference_fit_steps 3)" in film_oracle_markdown(report)


def test_free_factors_at_f_psis_own_values_give_its_film_table(tiny_corpus):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for net in bundle.hyperlora.nets:
            net.head_B[-1].weight.copy_(torch.randn(net.head_B[-1].weight.shape, generator=gen))
        s = encode_style_refs(bundle, [_clips(tiny_corpus, "Crouched")[0][0][:40]])
        steps = torch.tensor([999, 500, 0])
        want = bundle.hyperlora.film_table(s, bundle.denoiser, steps)
        got = bundle.hyperlora.factor_table(*bundle.hyperlora.factors(s), bundle.denoiser, steps)
    assert torch.allclose(got, want, atol=1e-5)


def test_too_few_clips_are_refused_naming_the_counts(tiny_corpus):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    crouched = _clips(tiny_corpus, "Crouched")
    with pytest.raises(ValueError, match=r"Crouched needs .* \(found 0, 2, 1\)"):
        film_oracle(bundle, "Crouched", [], crouched[:2], crouched[:1], OracleConfig(steps=1), log=lambda m: None)
