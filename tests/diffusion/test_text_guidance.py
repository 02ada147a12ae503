"""The text-guidance interval (SamplerConfig.text_guidance_start) in the sampler, against a hand-written CFG."""
from __future__ import annotations

import torch

from .conftest import plain_text_cfg, random_styles, random_text, run_tiny, sample_inputs, tiny_sampler

ATOL = 2e-4  # "equal to float tolerance": different batch sizes may round matmuls differently


def test_text_guidance_starts_at_its_fraction_of_the_reverse_process(tiny):
    """Before ``text_guidance_start`` text CFG is off (w_text 1) on every row, the style term kept; after, w_text."""
    lengths, seeds = [6, 5], [31, 32]
    tok, mask = random_text(2, 7)
    styles = random_styles(2, tiny.S, 7)
    has = torch.tensor([True, False])
    z, lm, _, _ = sample_inputs(tiny, lengths, seeds)
    half = run_tiny(tiny_sampler(tiny, w_text=4.0, text_guidance_start=0.5), tiny, lengths, seeds, tok, mask,
                    style=styles, has_style=has).z0
    ref = plain_text_cfg(tiny, 4, z, lm, tok, mask, [1.0, 1.0, 4.0, 4.0])
    assert torch.allclose(half[1], ref[1], atol=ATOL)
    assert not torch.allclose(half[1], plain_text_cfg(tiny, 4, z, lm, tok, mask, 4.0)[1], atol=1e-3)
    # off on every step is exactly w_text 1, for the styled row too
    never = run_tiny(tiny_sampler(tiny, w_text=4.0, text_guidance_start=1.0), tiny, lengths, seeds, tok, mask,
                     style=styles, has_style=has).z0
    one = run_tiny(tiny_sampler(tiny, w_text=1.0), tiny, lengths, seeds, tok, mask, style=styles, has_style=has).z0
    assert torch.allclose(never, one, atol=1e-6)
    always = run_tiny(tiny_sampler(tiny, w_text=4.0), tiny, lengths, seeds, tok, mask, style=styles,
                      has_style=has).z0
    for a, b in ((half, never), (half, always)):
        assert not torch.allclose(a[0], b[0], atol=1e-3)
