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
