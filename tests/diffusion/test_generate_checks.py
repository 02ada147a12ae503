"""The generation entry points at their edges: each count is checked on its own, the sampler gets both
constraint weights in their places, precomputed text features are counted by rows, references may be
tensors from an autograd graph, and a text encoder's mask arrives as bool whatever its dtype."""
from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import (encode_style_refs, encode_texts, generate, latent_shape,
                                               make_sampler, run_from_noise)
from hyperlora_core.diffusion.sampler import initial_noise
from hyperlora_core.models.config import DiffusionConfig


def test_generate_refuses_a_seed_count_that_differs_when_the_lengths_fit(tiny_bundle):
    with pytest.raises(ValueError, match=r"^generate: 2 prompts, 2 lengths, 1 seeds$"):
        generate(tiny_bundle.bundle, ["a", "b"], None, [8, 8], [0], SamplerConfig(steps=2))
    with pytest.raises(ValueError, match=r"^generate: 2 prompts, 1 lengths, 2 seeds$"):
        generate(tiny_bundle.bundle, ["a", "b"], None, [8], [0, 1], SamplerConfig(steps=2))


def test_the_sampler_gets_the_root_and_keyframe_weights_each_in_its_place(tiny_bundle):
    sampler = make_sampler(tiny_bundle.bundle, SamplerConfig(steps=2, root_weight=2.0, keyframe_weight=0.5))
    assert (sampler.constraint_guide.root_weight, sampler.constraint_guide.keyframe_weight) == (2.0, 0.5)


def test_precomputed_text_features_with_too_few_rows_are_refused_by_their_row_count(tiny_bundle):
    bundle = tiny_bundle.bundle
    tok, mask, u_tok, u_mask = encode_texts(bundle, ["a person walks"])
    assert tok.shape[1] != 1  # the message must count rows, not tokens
    sampler = make_sampler(bundle, SamplerConfig(steps=2))
    z = initial_noise([0, 1], [2, 2], *latent_shape(bundle))
    with pytest.raises(ValueError, match=r"^text_features: 1 rows for 2 clips$"):
        run_from_noise(bundle, sampler, z, torch.tensor([2, 2]), ["a", "b"], None, [0, 1],
                       text_features=(tok, mask, u_tok, u_mask))


def test_a_reference_given_as_a_tensor_that_requires_grad_encodes_as_its_array(tiny_bundle):
    clip = tiny_bundle.clips[0]
    as_tensor = torch.from_numpy(clip.copy()).requires_grad_(True)
    with torch.no_grad():
        from_array = encode_style_refs(tiny_bundle.bundle, [clip])
        from_tensor = encode_style_refs(tiny_bundle.bundle, [as_tensor])
    assert torch.equal(from_array, from_tensor)


class _IntMaskEncoder:
    """A text encoder whose mask is 0/1 integers (a valid encoder may return either; the sampler needs bool)."""

    def __init__(self, inner):
        self.inner = inner

    def encode(self, texts):
        tok, mask = self.inner.encode(texts)
        return tok, np.asarray(mask, dtype=np.int64)


def test_a_text_encoders_integer_mask_arrives_as_bool(tiny_bundle):
    bundle = SimpleNamespace(text_encoder=_IntMaskEncoder(tiny_bundle.bundle.text_encoder))
    tok, mask, u_tok, u_mask = encode_texts(bundle, ["a person walks", "a person waves"])
    assert (mask.dtype, u_mask.dtype, tok.dtype, u_tok.dtype) == (torch.bool,) * 2 + (torch.float32,) * 2
    ref = encode_texts(tiny_bundle.bundle, ["a person walks", "a person waves"])
    assert torch.equal(mask, torch.as_tensor(ref[1]).bool()) and torch.equal(tok, ref[0])


def test_the_sampler_runs_on_the_noise_schedule_the_bundle_was_trained_on(tiny_bundle):
    bundle = copy.copy(tiny_bundle.bundle)
    bundle.config = bundle.config.replace(diffusion=DiffusionConfig(zero_terminal_snr=True, beta_end=0.02))
    sampler = make_sampler(bundle, SamplerConfig(steps=2, steps_offset=1))
    assert sampler.schedule.zero_terminal_snr and sampler.schedule.beta_end == 0.02
    assert sampler.schedule.steps_offset == 1 and float(sampler.schedule.alpha_bar(999)) == 0.0


def test_the_unconditional_prompt_is_the_encoding_of_the_empty_text(tiny_bundle):
    _, _, u_tok, u_mask = encode_texts(tiny_bundle.bundle, ["a person walks"])
    tok, mask = tiny_bundle.bundle.text_encoder.encode([""])
    assert torch.equal(u_tok, torch.as_tensor(tok, dtype=torch.float32)) and torch.equal(u_mask, torch.as_tensor(mask))


def test_two_references_in_one_batch_each_give_their_own_embedding(tiny_bundle):
    a, b = tiny_bundle.clips[0], tiny_bundle.clips[2]
    cfg = SamplerConfig(steps=2, style_guidance=False)
    both = generate(tiny_bundle.bundle, ["x", "x", "x"], [a, b, a], [16, 16, 16], [0, 0, 0], cfg)
    with torch.no_grad():
        alone = encode_style_refs(tiny_bundle.bundle, [a, b]).numpy()
    np.testing.assert_allclose(both.style_embeddings, alone[[0, 1, 0]], atol=1e-6)
    assert not np.allclose(both.joints[0], both.joints[1])
    np.testing.assert_allclose(both.joints[0], both.joints[2], atol=1e-5)


def test_a_reused_reference_runs_the_hypernetwork_for_one_row(tiny_bundle):
    clip = tiny_bundle.clips[1]
    cfg = SamplerConfig(steps=2, style_guidance=False)
    sampler = make_sampler(tiny_bundle.bundle, cfg)
    rows = []
    tables = sampler.film_tables
    sampler.film_tables = lambda styles: rows.append(styles.shape[0]) or tables(styles)
    generate(tiny_bundle.bundle, ["x", "y", "z"], [clip, clip, None], [16, 16, 16], [0, 1, 2], cfg, sampler=sampler)
    assert rows == [1]


def test_a_row_without_a_reference_is_unstylized_even_with_a_precomputed_embedding(tiny_bundle):
    clip = tiny_bundle.clips[0]
    cfg = SamplerConfig(steps=2, style_guidance=False)
    with torch.no_grad():
        emb = encode_style_refs(tiny_bundle.bundle, [clip, clip]).numpy()
    mixed = generate(tiny_bundle.bundle, ["x", "x"], [clip, None], [16, 16], [0, 0], cfg, style_embeddings=emb)
    plain = generate(tiny_bundle.bundle, ["x", "x"], None, [16, 16], [0, 0], cfg)
    assert mixed.has_style.tolist() == [True, False]
    assert np.isnan(mixed.style_embeddings[1]).all()
    np.testing.assert_array_equal(mixed.joints[1], plain.joints[1])
    assert not np.allclose(mixed.joints[0], plain.joints[0])
    # with a reference on every row, the style mask still decides: row 1 stays unstylized
    masked = generate(tiny_bundle.bundle, ["x", "x"], [clip, clip], [16, 16], [0, 0], cfg, style_embeddings=emb,
                      style_mask=torch.tensor([True, False]))
    assert masked.has_style.tolist() == [True, False]
    np.testing.assert_array_equal(masked.joints[1], plain.joints[1])


def test_given_film_tables_and_text_features_are_what_the_clips_follow(tiny_bundle):
    bundle = tiny_bundle.bundle
    a, b = tiny_bundle.clips[0], tiny_bundle.clips[2]
    cfg = SamplerConfig(steps=2, style_guidance=False)
    sampler = make_sampler(bundle, cfg)
    with torch.no_grad():
        tables_b = sampler.film_tables(encode_style_refs(bundle, [b]))
    as_b = generate(bundle, ["x"], [b], [16], [0], cfg)
    a_with_b_tables = generate(bundle, ["x"], [a], [16], [0], cfg, film_tables=tables_b)
    np.testing.assert_allclose(a_with_b_tables.joints[0], as_b.joints[0], atol=1e-5)
    other = encode_texts(bundle, ["a person jumps high"])
    jumps = generate(bundle, ["a person jumps high"], None, [16], [0], cfg)
    told = generate(bundle, ["x"], None, [16], [0], cfg, text_features=other)
    np.testing.assert_allclose(told.joints[0], jumps.joints[0], atol=1e-5)


def test_a_noise_tensor_longer_than_every_clip_samples_as_the_trimmed_one(tiny_bundle):
    bundle = tiny_bundle.bundle
    cfg = SamplerConfig(steps=2, style_guidance=False)
    sampler = make_sampler(bundle, cfg)
    z = initial_noise([3, 4], [2, 2], *latent_shape(bundle))
    padded = torch.cat([z, torch.zeros_like(z[:, :1])], dim=1)
    trimmed = run_from_noise(bundle, sampler, z, torch.tensor([2, 2]), ["x", "y"], None, [3, 4])
    longer = run_from_noise(bundle, sampler, padded, torch.tensor([2, 2]), ["x", "y"], None, [3, 4])
    for b in range(2):
        np.testing.assert_allclose(longer.joints[b], trimmed.joints[b], atol=1e-5)


@pytest.mark.parametrize("call, message", [
    (lambda m: generate(m, ["x"], None, [3], [0]), r"^lengths: every clip needs at least 4 frames, found \[3\]$"),
    (lambda m: encode_style_refs(m, [np.full((8, 263), np.nan, dtype=np.float32)]),
     r"^style reference 0: contains NaN or inf$"),
    (lambda m: generate(m, ["x", "y"], None, [8, 8], [0, 1], SamplerConfig(steps=2),
                        style_embeddings=np.zeros((1, 16), dtype=np.float32)),
     r"^style_embeddings: 1 rows for 2 prompts$"),
    (lambda m: generate(m, ["x"], None, [8], [0], SamplerConfig(steps=2), style_embeddings=np.full((1, 16), np.nan),
                        style_mask=torch.tensor([True])),
     r"^style_embeddings: a stylized row \(style_mask True\) is not finite$"),
    (lambda m: generate(m, ["x", "y"], [None], [8, 8], [0, 1], SamplerConfig(steps=2)),
     r"^style_refs: 1 references for 2 prompts$"),
    (lambda m: generate(m, ["x"], None, [8], [0], SamplerConfig(steps=2), style_embeddings=np.zeros((1, 16)),
                        film_tables=torch.zeros(2, 3, 3, 4)),
     r"^film_tables: 2 rows for 1 prompts$"),
])
def test_each_refusal_of_the_generation_inputs_reads_as_written(tiny_bundle, call, message):
    with pytest.raises(ValueError, match=message):
        call(tiny_bundle.bundle)


def test_run_from_noise_counts_the_prompts_against_the_noise_rows(tiny_bundle):
    bundle = tiny_bundle.bundle
    sampler = make_sampler(bundle, SamplerConfig(steps=2))
    z = initial_noise([0, 1], [2, 2], *latent_shape(bundle))
    with pytest.raises(ValueError, match=r"^texts: 1 prompts for 2 clips$"):
        run_from_noise(bundle, sampler, z, torch.tensor([2, 2]), ["x"], None, [0, 1])
