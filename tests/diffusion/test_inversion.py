"""DDIM inversion on a tiny real denoiser, and style transfer end to end on a tiny bundle."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import encode_motion
from hyperlora_core.diffusion.inversion import ddim_invert, transfer
from hyperlora_core.diffusion.sampler import StylizedSampler, initial_noise, lengths_to_mask

from .conftest import random_text, uncond_text


def _rel(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return ((a - b).flatten(1).norm(dim=1) / b.flatten(1).norm(dim=1))


def _roundtrip(tiny, steps: int, condition: str, start: str = "reference"):
    lengths = [8, 6]
    lm = lengths_to_mask(torch.tensor(lengths))
    z0 = 0.8 * initial_noise([5, 6], lengths, tiny.J, tiny.D)
    tok, mask = random_text(2, 0)
    ut, um = uncond_text()
    # reverse with exactly the prediction the inversion used: v_u (w_text 0) or v_t (w_text 1), no style
    cfg = SamplerConfig(steps=steps, w_text=0.0 if condition == "uncond" else 1.0, style_guidance=False)
    sampler = StylizedSampler(tiny.denoiser, tiny.style_encoder, tiny.hyperlora, cfg=cfg)
    c_tok, c_mask = (ut, um) if condition == "uncond" else (tok, mask)
    z_T, traj = ddim_invert(tiny.denoiser, sampler.schedule, z0, lm, c_tok, c_mask, steps, start=start,
                            return_trajectory=True)
    # "reference": the clean latent stands for t = 0 (K - 1 moves); "clean": one move more, from ᾱ = 1
    assert len(traj) == steps + (start == "clean") and torch.equal(traj[-1], z_T)
    assert bool((z_T[1, 6:] == 0).all())
    rec = sampler.sample(z_T, lm, tok, mask, ut, um).z0
    return _rel(rec, z0), z0, z_T, lm


@pytest.mark.parametrize("start", ["reference", "clean"])
def test_inversion_then_unstylized_reverse_reconstructs_the_latent(tiny, start):
    err20, z0, z_T, lm = _roundtrip(tiny, 20, "uncond", start)
    err50, *_ = _roundtrip(tiny, 50, "uncond", start)
    # measured on this tiny random model: ~0.125 (20 steps), ~0.054 (50 steps); first order in the step
    assert bool((err20 < 0.2).all()), err20
    assert bool((err50 < 0.5 * err20).all()), (err50, err20)
    # and far closer than sampling from fresh noise would be
    tok, mask = random_text(2, 0)
    ut, um = uncond_text()
    sampler = StylizedSampler(tiny.denoiser, cfg=SamplerConfig(steps=20, w_text=0.0, style_guidance=False))
    fresh = sampler.sample(initial_noise([77, 78], [8, 6], tiny.J, tiny.D), lm, tok, mask, ut, um).z0
    assert bool((_rel(fresh, z0) > 4 * err20).all())
    # inverted latents look like noise of the first level's scale, not like the source
    assert float(z_T.std()) > float(z0.std()) * 0.8


def test_text_conditioned_inversion_reconstructs_too(tiny):
    err, *_ = _roundtrip(tiny, 20, "text")
    assert bool((err < 0.2).all()), err


def test_transfer_end_to_end(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    sources = [clips[0], clips[1]]  # 60 and 44 frames
    # unstylized, unguided, unconditional reverse: transfer must give back the source's latent
    cfg = SamplerConfig(steps=20, w_text=0.0, style_guidance=False)
    res = transfer(bundle, sources, ["a person walks", "a person jumps"], None, cfg)
    assert res.lengths.tolist() == [60, 44]
    assert [f.shape for f in res.features] == [(60, 263), (44, 263)]
    assert res.seeds.tolist() == [-1, -1] and not res.has_style.any()
    z_src, lat_len = encode_motion(bundle, sources)
    for b, n in enumerate(lat_len.tolist()):
        err = np.linalg.norm(res.latents[b] - z_src[b, :n].numpy()) / np.linalg.norm(z_src[b, :n].numpy())
        assert err < 0.25, (b, err)
    # the real thing: target text + a style reference, with guidance
    styled = transfer(bundle, sources, ["a person walks", "a person jumps"], [clips[2], None],
                      SamplerConfig(steps=4))
    assert styled.has_style.tolist() == [True, False]
    assert np.isfinite(styled.style_embeddings[0]).all() and np.isnan(styled.style_embeddings[1]).all()
    assert all(np.isfinite(f).all() for f in styled.features)
    # text-conditioned inversion: inverted under the source captions and sampled back under the same captions
    # with exactly that prediction (w_text 1, no style), it gives back the source's latent too
    captions = ["a person walks", "a person jumps"]
    text_cfg = SamplerConfig(steps=20, w_text=1.0, style_guidance=False, inversion_condition="text")
    both = transfer(bundle, sources, captions, None, text_cfg, source_texts=captions)
    assert both.lengths.tolist() == [60, 44]
    for b, n in enumerate(lat_len.tolist()):
        err = np.linalg.norm(both.latents[b] - z_src[b, :n].numpy()) / np.linalg.norm(z_src[b, :n].numpy())
        assert err < 0.25, (b, err)
    # ... and the captions are what it inverted under: other source texts give another clip
    other = transfer(bundle, sources, captions, None, text_cfg, source_texts=["a person kicks", "a person sits"])
    assert not np.allclose(other.latents[0], both.latents[0], atol=1e-4)
    with pytest.raises(ValueError, match="one source text per source"):
        transfer(bundle, sources, captions, None, text_cfg)


def test_the_two_inversion_starts_differ_by_the_first_move_only(tiny):
    """"clean" = one move clean -> t_K, then exactly the "reference" moves from there."""
    lengths = [8]
    lm = lengths_to_mask(torch.tensor(lengths))
    z0 = 0.8 * initial_noise([5], lengths, tiny.J, tiny.D)
    ut, um = uncond_text()
    sch = StylizedSampler(tiny.denoiser, cfg=SamplerConfig(steps=10)).schedule
    _, clean = ddim_invert(tiny.denoiser, sch, z0, lm, ut, um, 10, start="clean", return_trajectory=True)
    ref = ddim_invert(tiny.denoiser, sch, clean[1], lm, ut, um, 10, start="reference")
    assert torch.allclose(ref, clean[-1], atol=1e-6)
    assert not torch.allclose(ddim_invert(tiny.denoiser, sch, z0, lm, ut, um, 10), clean[-1], atol=1e-4)
    with pytest.raises(ValueError, match="start"):
        ddim_invert(tiny.denoiser, sch, z0, lm, ut, um, 10, start="noise")
