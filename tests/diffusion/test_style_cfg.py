"""SamplerConfig.style_cfg "stylized": a style row is text CFG inside the stylized model, both branches under the
style's FiLM; rows without a style, and the paper's rule, are untouched."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig

from .conftest import plain_text_cfg, random_styles, run_tiny, sample_inputs, tiny_sampler

LENGTHS, SEEDS = [6, 5], [3, 4]


def test_a_style_row_is_text_cfg_of_the_stylized_model(tiny):
    z, lm, tok, mask = sample_inputs(tiny, LENGTHS, SEEDS)
    styles = random_styles(2, tiny.S, seed=5)
    sampler = tiny_sampler(tiny, w_text=3.0, w_style=2.0, style_guidance=False, style_cfg="stylized")
    out = run_tiny(sampler, tiny, LENGTHS, SEEDS, tok, mask, style=styles)
    want = plain_text_cfg(tiny, 4, z, lm, tok, mask, 3.0, film=sampler.film_tables(styles))
    assert torch.allclose(out.z0, want, atol=1e-5)


def test_it_differs_from_the_paper_rule_and_leaves_unstyled_rows_alone(tiny):
    _, _, tok, mask = sample_inputs(tiny, LENGTHS, SEEDS)
    styles = random_styles(2, tiny.S, seed=5)
    has = torch.tensor([True, False])
    kw = dict(w_text=3.0, w_style=2.0, style_guidance=False)
    paper = run_tiny(tiny_sampler(tiny, **kw), tiny, LENGTHS, SEEDS, tok, mask, style=styles, has_style=has)
    stylized = run_tiny(tiny_sampler(tiny, style_cfg="stylized", **kw), tiny, LENGTHS, SEEDS, tok, mask, style=styles,
                        has_style=has)
    assert not torch.allclose(paper.z0[0], stylized.z0[0], atol=1e-4)
    assert torch.allclose(paper.z0[1], stylized.z0[1], atol=1e-6)
    # w_text 1: both rules reduce to the stylized conditional prediction v_ts alone (the paper's at w_style 1)
    one = dict(w_text=1.0, w_style=1.0, style_guidance=False)
    a = run_tiny(tiny_sampler(tiny, **one), tiny, LENGTHS, SEEDS, tok, mask, style=styles)
    b = run_tiny(tiny_sampler(tiny, style_cfg="stylized", **one), tiny, LENGTHS, SEEDS, tok, mask, style=styles)
    assert torch.allclose(a.z0, b.z0, atol=1e-5)


def test_an_unknown_rule_is_refused_naming_the_field():
    with pytest.raises(ValueError, match="SamplerConfig.style_cfg"):
        SamplerConfig(style_cfg="joint")
    assert "style_cfg" not in SamplerConfig().to_dict()


def test_w_text_stylized_guides_the_style_rows_alone_and_defaults_to_w_text(tiny):
    z, lm, tok, mask = sample_inputs(tiny, LENGTHS, SEEDS)
    styles = random_styles(2, tiny.S, seed=5)
    has = torch.tensor([True, False])
    kw = dict(w_style=2.0, style_guidance=False, style_cfg="stylized")
    split = run_tiny(tiny_sampler(tiny, w_text=3.0, w_text_stylized=2.0, **kw), tiny, LENGTHS, SEEDS, tok, mask,
                     style=styles, has_style=has)
    at2 = run_tiny(tiny_sampler(tiny, w_text=2.0, **kw), tiny, LENGTHS, SEEDS, tok, mask, style=styles, has_style=has)
    at3 = run_tiny(tiny_sampler(tiny, w_text=3.0, **kw), tiny, LENGTHS, SEEDS, tok, mask, style=styles, has_style=has)
    assert torch.allclose(split.z0[0], at2.z0[0], atol=1e-6)  # the style row: text CFG at 2 inside its model
    assert torch.allclose(split.z0[1], at3.z0[1], atol=1e-6)  # the row without a style keeps w_text 3
    assert not torch.allclose(at2.z0[0], at3.z0[0], atol=1e-4)
    none = run_tiny(tiny_sampler(tiny, w_text=3.0, w_text_stylized=None, **kw), tiny, LENGTHS, SEEDS, tok, mask,
                    style=styles, has_style=has)
    assert torch.equal(none.z0, at3.z0)


@pytest.mark.parametrize("bad", [-1.0, True, "2"])
def test_a_bad_w_text_stylized_is_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match="SamplerConfig.w_text_stylized"):
        SamplerConfig(w_text_stylized=bad)
    assert "w_text_stylized" not in SamplerConfig().to_dict()
    assert SamplerConfig.from_dict(SamplerConfig(w_text_stylized=2.0).to_dict()).w_text_stylized == 2.0
