"""The sampler's inputs: seeded noise and masks exactly as documented, prompts and the empty prompt of
different token lengths, and the empty prompt given once or per row."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.diffusion.sampler import _pad_tokens, initial_noise, lengths_to_mask

from .conftest import TEXT_DIM, random_styles, random_text, sample_inputs, tiny_sampler, uncond_text


def test_initial_noise_is_each_seeds_own_draw_zero_padded_to_the_asked_length():
    z = initial_noise([7, 8], [3, 1], joints=2, dim=5, max_len=4)
    assert z.shape == (2, 4, 2, 5) and z.dtype == torch.float32
    torch.testing.assert_close(z[0, :3], torch.randn((3, 2, 5), generator=torch.Generator().manual_seed(7)),
                               rtol=0, atol=0)
    torch.testing.assert_close(z[1, :1], torch.randn((1, 2, 5), generator=torch.Generator().manual_seed(8)),
                               rtol=0, atol=0)
    assert (z[0, 3:] == 0).all() and (z[1, 1:] == 0).all()
    z64 = initial_noise([7], [3], 2, 5, dtype=torch.float64)
    assert z64.dtype == torch.float64
    torch.testing.assert_close(
        z64[0], torch.randn((3, 2, 5), generator=torch.Generator().manual_seed(7), dtype=torch.float64), rtol=0, atol=0)


def test_initial_noise_refuses_what_it_cannot_draw_by_its_full_message():
    with pytest.raises(ValueError, match=r"^initial_noise: 2 seeds for 1 lengths$"):
        initial_noise([1, 2], [3], 2, 5)
    with pytest.raises(ValueError, match=r"^initial_noise: latent lengths must be >= 1, found \[3, 0\]$"):
        initial_noise([1, 2], [3, 0], 2, 5)
    with pytest.raises(ValueError, match=r"^initial_noise: max_len 2 shorter than the longest clip 3$"):
        initial_noise([1, 2], [3, 1], 2, 5, max_len=2)


def test_a_mask_is_a_prefix_per_row_as_long_as_asked_on_the_lengths_device():
    mask = lengths_to_mask(torch.tensor([2, 0, 3]), max_len=5)
    assert mask.dtype == torch.bool and mask.tolist() == [[True, True, False, False, False], [False] * 5,
                                                           [True, True, True, False, False]]
    assert lengths_to_mask([1, 3]).tolist() == [[True, False, False], [True, True, True]]
    meta = lengths_to_mask(torch.tensor([2, 3], device="meta"), max_len=4)  # no data: only where it lives
    assert meta.device.type == "meta" and meta.shape == (2, 4)


def test_shorter_token_sequences_are_padded_with_masked_zeros_at_the_end():
    tok, mask = random_text(2, seed=1, real_tokens=3)
    padded, pmask = _pad_tokens(tok, mask, 9)
    assert padded.shape == (2, 9, TEXT_DIM) and pmask.shape == (2, 9)
    torch.testing.assert_close(padded[:, :6], tok, rtol=0, atol=0)
    assert (padded[:, 6:] == 0).all() and not pmask[:, 6:].any() and torch.equal(pmask[:, :6], mask)
    same, smask = _pad_tokens(tok, mask, 6)
    assert same is tok and smask is mask


@pytest.mark.parametrize("longer", ["text", "uncond"])
def test_prompts_and_the_empty_prompt_may_have_different_token_lengths(tiny, longer):
    """Padding is masked, so a prompt encoded to fewer tokens samples exactly what its zero-padded copy does."""
    sampler = tiny_sampler(tiny, steps=3, style_guidance=False)
    z, lm, tok, mask = sample_inputs(tiny, [4, 3], [1, 2])
    ut, um = uncond_text()
    if longer == "text":
        short_u, short_um = ut[:, :3], um[:, :3]
        padded_u, padded_um = _pad_tokens(short_u, short_um, tok.shape[1])
        args_short, args_padded = (tok, mask, short_u, short_um), (tok, mask, padded_u, padded_um)
    else:
        short_t, short_m = tok[:, :4], mask[:, :4]
        padded_t, padded_m = _pad_tokens(short_t, short_m, ut.shape[1])
        args_short, args_padded = (short_t, short_m, ut, um), (padded_t, padded_m, ut, um)
    style = random_styles(2, tiny.S, 3)
    a = sampler.sample(z, lm, *args_short, style=style).z0
    b = sampler.sample(z, lm, *args_padded, style=style).z0
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_the_empty_prompt_given_once_or_once_per_row_samples_the_same(tiny):
    sampler = tiny_sampler(tiny, steps=3, style_guidance=False)
    z, lm, tok, mask = sample_inputs(tiny, [4, 3, 2], [1, 2, 3])
    ut, um = uncond_text()
    once = sampler.sample(z, lm, tok, mask, ut, um)
    per_row = sampler.sample(z, lm, tok, mask, ut.expand(3, -1, -1).clone(), um.expand(3, -1).clone())
    torch.testing.assert_close(once.z0, per_row.z0, rtol=0, atol=0)
    assert once.trajectory is None  # only kept when asked for


def test_a_latent_mask_of_zeros_and_ones_samples_as_its_boolean_twin(tiny):
    sampler = tiny_sampler(tiny, steps=3)
    z, lm, tok, mask = sample_inputs(tiny, [4, 2], [1, 2])
    ut, um = uncond_text()
    style = random_styles(2, tiny.S, 5)
    as_bool = sampler.sample(z, lm, tok, mask, ut, um, style=style)
    as_int = sampler.sample(z, lm.long(), tok, mask, ut, um, style=style, has_style=[1, 1])
    torch.testing.assert_close(as_int.z0, as_bool.z0, rtol=0, atol=0)
    assert (as_int.z0[1, 2:] == 0).all()
