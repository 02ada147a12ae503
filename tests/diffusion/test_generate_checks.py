"""The generation entry points at their edges: each count is checked on its own, the sampler gets both
constraint weights in their places, precomputed text features are counted by rows, references may be
tensors from an autograd graph, and a text encoder's mask arrives as bool whatever its dtype."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import (encode_style_refs, encode_texts, generate, latent_shape,
                                               make_sampler, run_from_noise)
from hyperlora_core.diffusion.sampler import initial_noise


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
