"""transfer(): each precomputed input the batch pipeline hands it is used, and gives what computing it here would;
the inversion runs under the empty prompt from the configured start; bad calls say what was wrong."""
from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.constraints import MotionConstraints
from hyperlora_core.diffusion.generate import (TextFeatures, encode_motion, encode_style_refs, encode_texts,
                                               make_sampler, run_from_noise)
from hyperlora_core.diffusion.inversion import ddim_invert, transfer
from hyperlora_core.diffusion.sampler import lengths_to_mask

TEXTS = ["a person walks", "a person jumps"]
CFG = SamplerConfig(steps=4, w_text=2.0, w_style=1.5)


def _same(a, b, atol=1e-5) -> bool:
    return all(np.allclose(x, y, atol=atol) for x, y in zip(a.latents, b.latents, strict=True))


def _by_hand(bundle, sources, refs, cfg):
    """The documented transfer written out: VAE mean, inversion under "" from cfg.inversion_start, reverse."""
    sampler = make_sampler(bundle, cfg)
    z0, lat_len = encode_motion(bundle, sources)
    _, _, u_tok, u_mask = encode_texts(bundle, [""])
    z_T = ddim_invert(bundle.denoiser, sampler.schedule, z0, lengths_to_mask(lat_len, z0.shape[1]), u_tok, u_mask,
                      cfg.steps, start=cfg.inversion_start)
    return run_from_noise(bundle, sampler, z_T, lat_len, TEXTS, refs, [-1] * len(sources))


@pytest.fixture(scope="module")
def case(tiny_bundle):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips
    return bundle, [clips[0], clips[1]], [clips[2], clips[3]]


@pytest.mark.parametrize("start", ["reference", "clean"])
def test_transfer_is_the_inversion_under_the_empty_prompt_from_the_configured_start(case, start):
    bundle, sources, refs = case
    cfg = CFG.replace(inversion_start=start)
    got = transfer(bundle, sources, TEXTS, refs, cfg)
    assert _same(got, _by_hand(bundle, sources, refs, cfg))
    other = "clean" if start == "reference" else "reference"
    assert not _same(got, _by_hand(bundle, sources, refs, CFG.replace(inversion_start=other)), atol=1e-4)


def test_precomputed_style_embeddings_and_film_tables_are_used(case):
    bundle, sources, refs = case
    want = transfer(bundle, sources, TEXTS, refs, CFG)
    emb = encode_style_refs(bundle, refs)
    assert _same(transfer(bundle, sources, TEXTS, None, CFG, style_embeddings=emb), want)
    sampler = make_sampler(bundle, CFG)
    tables = sampler.film_tables(emb)
    assert _same(transfer(bundle, sources, TEXTS, None, CFG, style_embeddings=emb, film_tables=tables), want)
    # the denoiser is modulated by the tables given, not by tables recomputed from the embeddings
    moved = transfer(bundle, sources, TEXTS, None, CFG, style_embeddings=emb, film_tables=tables + 0.5)
    assert not _same(moved, want, atol=1e-4)


def test_a_style_mask_leaves_its_false_rows_unstylized(case):
    bundle, sources, refs = case
    emb = encode_style_refs(bundle, refs)
    masked = transfer(bundle, sources, TEXTS, None, CFG, style_embeddings=emb,
                      style_mask=torch.tensor([True, False]))
    assert masked.has_style.tolist() == [True, False]
    plain = transfer(bundle, sources, TEXTS, None, CFG)
    styled = transfer(bundle, sources, TEXTS, refs, CFG)
    assert np.allclose(masked.latents[1], plain.latents[1], atol=1e-5)
    assert np.allclose(masked.latents[0], styled.latents[0], atol=1e-5)


def test_precomputed_text_features_replace_the_text_encoder_for_both_passes(case):
    bundle, sources, refs = case
    want = transfer(bundle, sources, TEXTS, refs, CFG)
    feats = TextFeatures(*encode_texts(bundle, TEXTS))
    assert _same(transfer(bundle, sources, TEXTS, refs, CFG, text_features=feats), want)
    other = TextFeatures(*encode_texts(bundle, ["a person kicks", "a person sits down"]))
    assert not _same(transfer(bundle, sources, TEXTS, refs, CFG, text_features=other), want, atol=1e-4)


def test_constraints_reach_the_reverse_process(case):
    bundle, sources, refs = case
    cfg = CFG.replace(constraint_lambda=1.0)
    frames = max(len(s) for s in sources) // 4 * 4
    target = torch.zeros(2, frames, 2)
    target[:, :, 0] = torch.linspace(0, 3, frames)  # walk 3 m along x
    cons = MotionConstraints(root_xz=target)
    free = transfer(bundle, sources, TEXTS, refs, cfg)
    held = transfer(bundle, sources, TEXTS, refs, cfg, constraints=cons)
    assert not _same(free, held, atol=1e-4)


def test_a_prebuilt_sampler_is_used_and_one_from_another_config_refused(case):
    bundle, sources, refs = case
    want = transfer(bundle, sources, TEXTS, refs, CFG)
    assert _same(transfer(bundle, sources, TEXTS, refs, CFG, sampler=make_sampler(bundle, CFG)), want)
    with pytest.raises(ValueError, match="^" + re.escape("sampler: made from another bundle or SamplerConfig than "
                                                         "this call's") + "$"):
        transfer(bundle, sources, TEXTS, refs, CFG, sampler=make_sampler(bundle, CFG.replace(steps=5)))


def test_bad_calls_say_what_was_wrong(case):
    bundle, sources, refs = case
    with pytest.raises(ValueError, match=r"^transfer: 2 sources, 1 texts$"):
        transfer(bundle, sources, TEXTS[:1], refs, CFG)
    with pytest.raises(ValueError, match=re.escape("source clip 1: expected an array (T, 263), found shape (40, 3)")):
        transfer(bundle, [sources[0], np.zeros((40, 3), np.float32)], TEXTS, refs, CFG)
    text_cfg = CFG.replace(inversion_condition="text")
    message = "transfer: inversion_condition='text' needs one source text per source"
    for source_texts in (None, ["only one"]):
        with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
            transfer(bundle, sources, TEXTS, refs, text_cfg, source_texts=source_texts)
