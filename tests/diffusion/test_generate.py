"""generate() on a tiny bundle: shapes, rounding, style embeddings, determinism, the precompute path."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.constraints import MotionConstraints
from hyperlora_core.diffusion.generate import (GenerationResult, encode_style_refs, generate, latent_shape, make_sampler,
                                               round_lengths)
from hyperlora_core.motion import features_to_joints

CFG = SamplerConfig(steps=4)


def test_round_lengths():
    assert round_lengths([37, 40, 199, 4]).tolist() == [36, 40, 196, 4]
    with pytest.raises(ValueError):
        round_lengths([3])


def test_generate_shapes_and_embeddings(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    texts = ["a person walks forward", "a person waves", "a person jumps"]
    res = generate(bundle, texts, [clips[0], None, clips[0]], [37, 24, 40], [1, 2, 3], CFG)
    assert len(res) == 3 and res.lengths.tolist() == [36, 24, 40]
    assert [f.shape for f in res.features] == [(36, 263), (24, 263), (40, 263)]
    assert all(f.dtype == np.float32 and np.isfinite(f).all() for f in res.features)
    assert [j.shape for j in res.joints] == [(36, 22, 3), (24, 22, 3), (40, 22, 3)]
    assert [z.shape for z in res.latents] == [(9, 7, 8), (6, 7, 8), (10, 7, 8)]
    # joints are the features' recovery
    assert np.allclose(res.joints[0], features_to_joints(res.features[0]), atol=1e-4)
    # reference embeddings: the VAE mean, so deterministic; rows without a style are NaN
    ref = encode_style_refs(bundle, [clips[0]]).numpy()[0]
    assert np.allclose(res.style_embeddings[0], ref, atol=1e-6)
    assert np.allclose(res.style_embeddings[2], ref, atol=1e-6)
    assert np.isnan(res.style_embeddings[1]).all() and res.has_style.tolist() == [True, False, True]
    assert np.allclose(np.linalg.norm(res.generated_style_embeddings, axis=1), 1.0, atol=1e-5)
    padded, lengths = res.padded(196)
    assert padded.shape == (3, 196, 263) and (padded[1, 24:] == 0).all() and lengths.tolist() == [36, 24, 40]
    assert res.seeds.tolist() == [1, 2, 3]


def test_generate_is_batch_independent_and_deterministic(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    texts = ["a person walks forward", "a person waves", "a person jumps"]
    refs = [clips[0], None, clips[1]]
    a = generate(bundle, texts, refs, [36, 24, 40], [1, 2, 3], CFG)
    b = generate(bundle, texts, refs, [36, 24, 40], [1, 2, 3], CFG)
    assert len(a.features) == len(b.features) == 3 and a.lengths.tolist() == [36, 24, 40]
    assert all(np.array_equal(x, y) for x, y in zip(a.features, b.features, strict=True))  # byte-identical
    c = generate(bundle, [texts[2], texts[0]], [refs[2], refs[0]], [40, 36], [3, 1], CFG)
    assert np.allclose(a.features[0], c.features[1], atol=1e-3)
    assert np.allclose(a.features[2], c.features[0], atol=1e-3)
    d = generate(bundle, [texts[1]], None, [24], [2], CFG)  # the unstyled row alone, no styles at all
    assert np.allclose(a.features[1], d.features[0], atol=1e-3)


def test_precomputed_embeddings_and_tables_match_references(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    texts = ["a person walks forward", "a person jumps"]
    refs = [clips[3], clips[2]]
    direct = generate(bundle, texts, refs, [32, 32], [5, 6], CFG)
    s = encode_style_refs(bundle, refs)
    tables = make_sampler(bundle, CFG).film_tables(s)
    cached = generate(bundle, texts, None, [32, 32], [5, 6], CFG, style_embeddings=s, film_tables=tables)
    assert len(direct.features) == len(cached.features) == 2
    assert all(np.allclose(x, y, atol=1e-5) for x, y in zip(direct.features, cached.features, strict=True))
    # NaN rows in precomputed embeddings mean "no style"
    s2 = s.clone()
    s2[1] = float("nan")
    mixed = generate(bundle, texts, None, [32, 32], [5, 6], CFG, style_embeddings=s2)
    assert mixed.has_style.tolist() == [True, False]


def test_an_explicit_style_mask_says_which_rows_are_stylized_and_a_sampler_is_reused(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    texts = ["a person walks forward", "a person jumps"]
    s = encode_style_refs(bundle, [clips[3], clips[2]])
    sampler = make_sampler(bundle, CFG)
    tables = sampler.film_tables(s)
    nan_rows = s.clone()
    nan_rows[1] = float("nan")
    by_nan = generate(bundle, texts, None, [32, 32], [5, 6], CFG, style_embeddings=nan_rows, film_tables=tables)
    zero_rows = s.clone()
    zero_rows[1] = 0.0
    mask = torch.tensor([True, False])
    by_mask = generate(bundle, texts, None, [32, 32], [5, 6], CFG, style_embeddings=zero_rows, film_tables=tables,
                       style_mask=mask, sampler=sampler)
    assert by_mask.has_style.tolist() == [True, False]
    for x, y in zip(by_nan.features, by_mask.features, strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="style_mask True"):
        generate(bundle, texts, None, [32, 32], [5, 6], CFG, style_embeddings=nan_rows,
                 style_mask=torch.ones(2, dtype=torch.bool))
    with pytest.raises(ValueError, match="style_mask: expected a bool tensor of shape"):
        generate(bundle, texts, None, [32, 32], [5, 6], CFG, style_embeddings=s,
                 style_mask=torch.ones(3, dtype=torch.bool))
    other = SamplerConfig(steps=CFG.steps + 1, w_text=CFG.w_text, w_style=CFG.w_style)
    with pytest.raises(ValueError, match="another bundle or SamplerConfig"):
        generate(bundle, texts, None, [32, 32], [5, 6], other, style_embeddings=s, sampler=sampler)


def test_generate_with_constraints(tiny_bundle):
    bundle = tiny_bundle.bundle
    T = 32
    target = torch.stack([torch.zeros(T), 0.04 * torch.arange(T, dtype=torch.float32)], -1)[None].repeat(2, 1, 1)
    c = MotionConstraints(root_xz=target)
    plain = generate(bundle, ["walk", "walk"], None, [T, T], [8, 9], SamplerConfig(steps=6))
    guided = generate(bundle, ["walk", "walk"], None, [T, T], [8, 9], SamplerConfig(steps=6), constraints=c)

    def err(res):
        return np.array([np.mean(np.sum((j[:, 0, [0, 2]] - target[0].numpy()) ** 2, -1)) for j in res.joints])

    assert (err(guided) < err(plain)).all(), (err(guided), err(plain))


def _result(lengths: list[int]) -> GenerationResult:
    feats = [np.full((n, 263), float(b + 1), dtype=np.float64) for b, n in enumerate(lengths)]  # float64 on purpose
    empty = np.zeros((len(lengths), 4), np.float32)
    return GenerationResult(feats, [np.zeros((n, 22, 3), np.float32) for n in lengths],
                            [np.zeros((n // 4, 7, 8), np.float32) for n in lengths], np.array(lengths, np.int64),
                            np.ones(len(lengths), bool), empty, empty, np.arange(len(lengths), dtype=np.int64))


def test_padded_copies_each_clip_into_float32_zeros_as_long_as_the_longest_or_as_asked():
    res = _result([8, 4, 12])
    padded, lengths = res.padded()
    assert padded.dtype == np.float32 and padded.shape == (3, 12, 263)
    for b, n in enumerate([8, 4, 12]):
        assert (padded[b, :n] == b + 1).all() and (padded[b, n:] == 0).all()
    lengths[0] = 99
    assert res.lengths[0] == 8  # a copy: the result's own lengths stay
    assert res.padded(12)[0].shape == (3, 12, 263) and res.padded(16)[0].shape == (3, 16, 263)
    with pytest.raises(ValueError, match=r"^GenerationResult.padded: 11 frames is shorter than the longest clip$"):
        res.padded(11)


def test_the_latent_shape_is_read_from_the_bundles_config(tiny_bundle):
    cfg = tiny_bundle.bundle.config
    assert latent_shape(tiny_bundle.bundle) == (cfg.denoiser.num_joints, cfg.vae.latent_dim) == (7, 8)
