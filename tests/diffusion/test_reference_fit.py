"""The test-time reference fit (diffusion/reference_fit.py): off by default, lowers the reference's own denoising
loss, depends only on the reference and the settings, and leaves the bundle as it found it."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import (encode_motion, encode_style_refs, generate, make_sampler,
                                               style_film_tables)
from hyperlora_core.diffusion.reference_fit import fit_reference_factors
from hyperlora_core.pipeline.cache import sampler_style_key, style_key

CFG = SamplerConfig(steps=4)
FIT = dataclasses.replace(CFG, reference_fit_steps=40, reference_fit_lr=1e-2, reference_fit_batch=2)


def _latent(bundle, clip):
    z, lat_len = encode_motion(bundle, [clip])
    return z[0, : int(lat_len[0])]


def _loss(bundle, sampler, z, a, b, draws: int = 16) -> float:
    """The fit's objective on fixed (t, noise) draws over the sampler's timesteps, under factors (a, b)."""
    den, hyper, sch = bundle.denoiser, bundle.hyperlora, sampler.schedule
    g = torch.Generator().manual_seed(123)
    t = sampler.timesteps[torch.randint(len(sampler.timesteps), (draws,), generator=g)]
    z0 = z.unsqueeze(0).expand(draws, *z.shape)
    noise = torch.randn(z0.shape, generator=g)
    tok, tmask = bundle.text_encoder.encode([""])
    tok, tmask = torch.as_tensor(tok).expand(draws, -1, -1), torch.as_tensor(tmask).expand(draws, -1)
    with torch.no_grad():
        phi = den.film_inputs(den.time_embedding(t))
        pred = den(sch.add_noise(z0, noise, t), t, tok, tmask, torch.ones(z0.shape[:2], dtype=torch.bool),
                   film=den.film_from_phi(phi) + hyper.factor_delta(a, b, phi))
        return float((pred - sch.training_target(z0, noise, t)).pow(2).mean())


def test_off_by_default_the_tables_are_the_hypernetworks(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    assert SamplerConfig().reference_fit_steps == 0
    sampler = make_sampler(bundle, CFG)
    emb = encode_style_refs(bundle, clips[:2])
    assert torch.equal(style_film_tables(bundle, sampler, clips[:2], emb), sampler.film_tables(emb))


def test_the_fit_lowers_the_references_own_loss_from_the_hypernetworks_start(tiny_bundle):
    bundle, clip = tiny_bundle.bundle, tiny_bundle.clips[2]
    sampler = make_sampler(bundle, FIT)
    z, s = _latent(bundle, clip), encode_style_refs(bundle, [clip])[0]
    a0, b0 = bundle.hyperlora.factors(s[None])
    a, b, losses = fit_reference_factors(bundle, sampler, z, s)
    assert len(losses) == FIT.reference_fit_steps and all(np.isfinite(losses))
    before, after = _loss(bundle, sampler, z, a0, b0), _loss(bundle, sampler, z, a, b)
    assert after < 0.9 * before, (before, after)
    assert not torch.equal(a, a0) and not torch.equal(b, b0)


def test_fitted_tables_differ_from_the_hypernetworks_and_reach_the_sample(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    emb = encode_style_refs(bundle, [clips[0]])
    fitted = style_film_tables(bundle, make_sampler(bundle, FIT), [clips[0]], emb)
    plain = make_sampler(bundle, CFG).film_tables(emb)
    assert fitted.shape == plain.shape and not torch.allclose(fitted, plain)
    args = (["a person walks forward"], [clips[0]], [40], [5])
    with_fit, without = generate(bundle, *args, FIT), generate(bundle, *args, CFG)
    assert not np.allclose(with_fit.features[0], without.features[0])
    # the fit changes the FiLM tables only: the row's embedding (and so style guidance's target) is f_θ's
    assert np.allclose(with_fit.style_embeddings, without.style_embeddings)


def test_a_references_tables_do_not_depend_on_its_batch_and_repeat_exactly(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    sampler = make_sampler(bundle, FIT)
    alone = style_film_tables(bundle, sampler, [clips[1]], encode_style_refs(bundle, [clips[1]]))
    pair = style_film_tables(bundle, sampler, [clips[3], clips[1]], encode_style_refs(bundle, [clips[3], clips[1]]))
    # f_θ's embedding differs by float rounding (~1e-7) when encoded beside another clip; 40 Adam steps keep it small
    assert torch.allclose(pair[1], alone[0], atol=1e-4)
    again = style_film_tables(bundle, sampler, [clips[1]], encode_style_refs(bundle, [clips[1]]))
    assert torch.equal(again, alone)
    other_seed = make_sampler(bundle, dataclasses.replace(FIT, reference_fit_seed=1))
    assert not torch.equal(style_film_tables(bundle, other_seed, [clips[1]],
                                             encode_style_refs(bundle, [clips[1]])), alone)


def test_the_fit_leaves_the_bundle_frozen_and_unchanged(tiny_bundle):
    bundle, clip = tiny_bundle.bundle, tiny_bundle.clips[0]
    before = {k: v.clone() for k, v in bundle.hyperlora.state_dict().items()}
    before.update({f"den.{k}": v.clone() for k, v in bundle.denoiser.state_dict().items()})
    fit_reference_factors(bundle, make_sampler(bundle, FIT), _latent(bundle, clip), encode_style_refs(bundle, [clip])[0])
    after = {k: v for k, v in bundle.hyperlora.state_dict().items()}
    after.update({f"den.{k}": v for k, v in bundle.denoiser.state_dict().items()})
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not any(p.requires_grad for m in (bundle.denoiser, bundle.hyperlora) for p in m.parameters())


def test_the_cache_key_names_the_fit_and_keeps_the_old_key_without_it():
    feats = np.random.default_rng(0).standard_normal((40, 263)).astype(np.float32)
    assert sampler_style_key("h", feats, CFG) == style_key("h", feats, 4, 0)  # caches written before the fit stay valid
    keys = {sampler_style_key("h", feats, c) for c in (CFG, FIT, dataclasses.replace(FIT, reference_fit_steps=41),
                                                        dataclasses.replace(FIT, reference_fit_lr=2e-2),
                                                        dataclasses.replace(FIT, reference_fit_batch=3),
                                                        dataclasses.replace(FIT, reference_fit_seed=1),
                                                        dataclasses.replace(FIT, reference_fit_prior=1.0))}
    assert len(keys) == 7
    # a zero prior is the fit cached before the prior existed
    assert sampler_style_key("h", feats, dataclasses.replace(FIT, reference_fit_prior=0.0)) == \
        sampler_style_key("h", feats, FIT)


def test_the_prior_holds_the_fit_near_the_hypernetworks_factors_the_stronger_the_closer(tiny_bundle):
    bundle, clip = tiny_bundle.bundle, tiny_bundle.clips[2]
    z, s = _latent(bundle, clip), encode_style_refs(bundle, [clip])[0]
    a0, b0 = bundle.hyperlora.factors(s[None])

    def drift(prior: float) -> float:
        cfg = dataclasses.replace(FIT, reference_fit_prior=prior)
        a, b, _ = fit_reference_factors(bundle, make_sampler(bundle, cfg), z, s)
        return float(((a - a0).pow(2).sum() + (b - b0).pow(2).sum()) / (a0.pow(2).sum() + b0.pow(2).sum()))

    free, held, tight = drift(0.0), drift(1.0), drift(100.0)
    assert tight < held < free, (free, held, tight)
    assert tight < 0.2 * free


def test_until_keeps_the_fitted_tables_at_the_noisy_steps_and_the_hypernetworks_after_them(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    emb = encode_style_refs(bundle, clips[:2])
    whole = style_film_tables(bundle, make_sampler(bundle, FIT), clips[:2], emb)
    half_cfg = dataclasses.replace(FIT, reference_fit_until=0.5)
    assert half_cfg.fitted_steps() == 2 and FIT.fitted_steps() == FIT.steps
    half = style_film_tables(bundle, make_sampler(bundle, half_cfg), clips[:2], emb)
    plain = make_sampler(bundle, CFG).film_tables(emb)
    assert half.shape == whole.shape
    assert torch.equal(half[:, :2], whole[:, :2]) and torch.equal(half[:, 2:], plain[:, 2:])
    assert not torch.allclose(whole[:, 2:], plain[:, 2:])  # so the splice is what made them equal
    feats = np.random.default_rng(0).standard_normal((40, 263)).astype(np.float32)
    assert sampler_style_key("h", feats, half_cfg) != sampler_style_key("h", feats, FIT)
    assert sampler_style_key("h", feats, dataclasses.replace(FIT, reference_fit_until=1.0)) == \
        sampler_style_key("h", feats, FIT)


def test_noisiest_draws_the_fits_timesteps_from_the_noisiest_levels_only(tiny_bundle):
    bundle, clip = tiny_bundle.bundle, tiny_bundle.clips[1]
    z, s = _latent(bundle, clip), encode_style_refs(bundle, [clip])[0]

    def drawn(cfg) -> set[int]:
        sampler = make_sampler(bundle, cfg)
        seen, add_noise = set(), sampler.schedule.add_noise

        def spy(z0, noise, t):  # records the levels the fit noises at, then noises as before
            seen.update(int(v) for v in t)
            return add_noise(z0, noise, t)

        sampler.schedule.add_noise = spy
        a, b, _ = fit_reference_factors(bundle, sampler, z, s)
        return seen, a

    levels = sorted(int(t) for t in make_sampler(bundle, FIT).timesteps)
    every, a_every = drawn(FIT)
    half, a_half = drawn(dataclasses.replace(FIT, reference_fit_noisiest=0.5))
    top, _ = drawn(dataclasses.replace(FIT, reference_fit_noisiest=0.01))  # never fewer than one level
    assert every == set(levels) and half == set(levels[-2:]) and top == {levels[-1]}
    assert not torch.equal(a_every, a_half)
    feats = np.random.default_rng(0).standard_normal((40, 263)).astype(np.float32)
    assert sampler_style_key("h", feats, dataclasses.replace(FIT, reference_fit_noisiest=0.5)) != \
        sampler_style_key("h", feats, FIT)
    assert sampler_style_key("h", feats, dataclasses.replace(FIT, reference_fit_noisiest=1.0)) == \
        sampler_style_key("h", feats, FIT)


@pytest.mark.parametrize("field,value", [("reference_fit_steps", -1), ("reference_fit_batch", 0),
                                         ("reference_fit_lr", 0.0), ("reference_fit_seed", 1.5),
                                         ("reference_fit_steps", True), ("reference_fit_prior", -0.1),
                                         ("reference_fit_prior", True), ("reference_fit_until", 1.5),
                                         ("reference_fit_until", -0.1), ("reference_fit_noisiest", 0.0),
                                         ("reference_fit_noisiest", 1.2), ("reference_fit_noisiest", True)])
def test_bad_fit_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"SamplerConfig.{field}"):
        SamplerConfig(**{field: value})


def test_fit_settings_are_written_only_when_set():
    assert not any(k.startswith("reference_fit") for k in SamplerConfig().to_dict())
    assert FIT.to_dict()["reference_fit_steps"] == 40
    assert SamplerConfig.from_dict(FIT.to_dict()) == FIT


def test_a_caption_fit_conditions_on_the_references_caption_and_falls_back_to_the_empty_prompt(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    emb = encode_style_refs(bundle, [clips[0]])
    by_caption = dataclasses.replace(FIT, reference_fit_prompt="caption")
    empty = style_film_tables(bundle, make_sampler(bundle, FIT), [clips[0]], emb, ["a person walks forward."])
    captioned = style_film_tables(bundle, make_sampler(bundle, by_caption), [clips[0]], emb, ["a person walks forward."])
    uncaptioned = style_film_tables(bundle, make_sampler(bundle, by_caption), [clips[0]], emb, [None])
    assert torch.equal(uncaptioned, empty)  # no caption: the empty prompt, as "empty" always reads
    assert not torch.allclose(captioned, empty)
    # through generate(): a row's caption reaches the fit of its reference
    args = (["a person jumps"], [clips[0]], [40], [5], by_caption)
    assert not np.allclose(generate(bundle, *args, style_captions=["a person walks forward."]).features[0],
                           generate(bundle, *args).features[0])
    # and the cache key names the text the fit read
    f = clips[0]
    assert sampler_style_key("h", f, by_caption, None) == sampler_style_key("h", f, FIT, "a person walks forward.")
    assert sampler_style_key("h", f, by_caption, "a person walks forward.") != sampler_style_key("h", f, by_caption)
    with pytest.raises(ValueError, match="SamplerConfig.reference_fit_prompt"):
        SamplerConfig(reference_fit_prompt="text")
