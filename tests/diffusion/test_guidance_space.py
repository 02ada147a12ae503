"""Style guidance in motion space (``SamplerConfig.guidance_space="motion"``): the loss reads f_θ(E(D(ẑ0)))."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import generate, make_sampler

from .conftest import random_styles, sample_inputs, tiny_sampler, uncond_text


def test_the_space_is_latent_by_default_written_only_when_set_and_checked():
    assert SamplerConfig().guidance_space == "latent"
    assert "guidance_space" not in SamplerConfig().to_dict()  # shards written before it keep their sampler JSON
    assert SamplerConfig(guidance_space="motion").to_dict()["guidance_space"] == "motion"
    with pytest.raises(ValueError) as err:
        SamplerConfig(guidance_space="joints")
    assert str(err.value) == "SamplerConfig.guidance_space: expected one of ('latent', 'motion'), found 'joints'"


def test_reencode_is_the_vae_round_trip_with_the_clips_own_frames(tiny_bundle):
    b = tiny_bundle.bundle
    guide = make_sampler(b, SamplerConfig(steps=2)).constraint_guide
    torch.manual_seed(0)
    z0 = torch.randn(2, 6, 7, b.config.vae.latent_dim)
    lm = torch.tensor([[True] * 6, [True] * 4 + [False] * 2])
    got = guide.reencode(z0, lm)
    x = b.vae.decode(z0)
    want, _ = b.vae.encode(x, lm.repeat_interleave(4, dim=1))
    torch.testing.assert_close(got, want)
    assert float(got[1, 4:].abs().sum()) == 0.0  # frames past the clip's end stay masked
    short, _ = b.vae.encode(x[1:, :16], None)
    torch.testing.assert_close(got[1, :4], short[0], atol=1e-5, rtol=1e-4)  # padding does not leak in


def test_motion_space_guidance_changes_styled_rows_only_and_is_deterministic(tiny_bundle):
    b, clips = tiny_bundle.bundle, tiny_bundle.clips
    prompts, lengths, seeds = ["a person walks", "a person waves"], [40, 40], [1, 2]
    refs = [clips[2], None]
    runs = {space: generate(b, prompts, refs, lengths, seeds, SamplerConfig(steps=3, guidance_space=space))
            for space in ("latent", "motion")}
    again = generate(b, prompts, refs, lengths, seeds, SamplerConfig(steps=3, guidance_space="motion"))
    lat, mot = runs["latent"].latents, runs["motion"].latents
    assert not torch.allclose(torch.as_tensor(lat[0]), torch.as_tensor(mot[0]))
    assert torch.equal(torch.as_tensor(lat[1]), torch.as_tensor(mot[1]))  # no style, no style guidance
    assert torch.equal(torch.as_tensor(mot[0]), torch.as_tensor(again.latents[0]))


def test_motion_space_guidance_needs_the_vae(tiny):
    sampler = tiny_sampler(tiny, guidance_space="motion")
    z, lm, tok, tmask = sample_inputs(tiny, [4], [0])
    ut, um = uncond_text()
    with pytest.raises(ValueError, match="style guidance in motion space needs a constraint_guide"):
        sampler.sample(z, lm, tok, tmask, ut, um, style=random_styles(1, tiny.S, 0))
    tiny_sampler(tiny, guidance_space="motion", style_guidance=False).sample(z, lm, tok, tmask, ut, um,
                                                                             style=random_styles(1, tiny.S, 0))
