"""Precompute (DESIGN.md §5 step 2): text features per prompt chunk, style entry per reference.

The job wraps these in Ray tasks; they are plain functions of a model bundle so they run (and are
tested) without Ray. Each writes its result into the :class:`~.cache.TensorCache` under a content key
and does nothing when the entry is already there.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from ..diffusion.config import SamplerConfig
from ..diffusion.generate import encode_style_refs, make_sampler
from ..errors import InputError
from .cache import STYLE, TEXT, TensorCache, style_key, text_key

UNCOND_KEY_TEXTS = ("",)  # the classifier-free-guidance "empty prompt" is cached like a chunk of one


def load_bundle(weights: str):
    """The model bundle named by a job config: ``"embedded"`` (shipped) or a bundle directory."""
    from ..models.bundle import ModelBundle
    from ..weights import load_embedded_bundle

    if weights == "embedded":
        return load_embedded_bundle().eval()
    return ModelBundle.load(weights).eval()


def text_chunks(texts: Sequence[str], chunk_size: int) -> list[tuple[int, list[str]]]:
    """(chunk index, texts) pairs in order; chunk c holds texts [c·size, (c+1)·size)."""
    return [(c, list(texts[c * chunk_size:(c + 1) * chunk_size])) for c in range(-(-len(texts) // chunk_size))]


@torch.no_grad()
def precompute_text_chunk(bundle, model_hash: str, texts: Sequence[str], cache: TensorCache) -> str:
    """Encode one chunk of prompts (tokens [n, L, E], mask [n, L]) into the cache; returns its key."""
    key = text_key(model_hash, texts)
    if not cache.has(TEXT, key):
        tok, mask = bundle.text_encoder.encode(list(texts))
        cache.put(TEXT, key, {"tokens": torch.as_tensor(tok).float(), "mask": torch.as_tensor(mask).bool()},
                  {"texts": str(len(texts)), "model_hash": model_hash})
    return key


@torch.no_grad()
def precompute_style(bundle, model_hash: str, ref_id: str, features: np.ndarray, sampler: SamplerConfig,
                     cache: TensorCache) -> str:
    """f_θ embedding [S] and stylized FiLM tables [K, F, 2W] of one reference into the cache; returns its key."""
    key = style_key(model_hash, features, sampler.steps, sampler.steps_offset)
    if not cache.has(STYLE, key):
        try:
            emb = encode_style_refs(bundle, [features])
        except ValueError as exc:
            raise InputError(f"style reference {ref_id!r}", "cannot encode", found=str(exc)) from None
        table = make_sampler(bundle, sampler).film_tables(emb)
        cache.put(STYLE, key, {"embedding": emb[0].float(), "film": table[0].float()},
                  {"id": ref_id, "model_hash": model_hash, "steps": str(sampler.steps)})
    return key


def text_task(weights: str, model_hash: str, chunks: list[list[str]], cache: str, threads: int = 1) -> int:
    """Body of one text precompute task: load the bundle, cache each chunk; returns the chunks done."""
    torch.set_num_threads(max(1, int(threads)))
    bundle, store = load_bundle(weights), TensorCache(cache)
    for texts in chunks:
        precompute_text_chunk(bundle, model_hash, texts, store)
    return len(chunks)


def style_task(weights: str, model_hash: str, refs: list[tuple[str, np.ndarray]], sampler: SamplerConfig,
               cache: str, threads: int = 1) -> int:
    """Body of one style precompute task: cache each (id, features) reference; returns the references done."""
    torch.set_num_threads(max(1, int(threads)))
    bundle, store = load_bundle(weights), TensorCache(cache)
    for ref_id, features in refs:
        precompute_style(bundle, model_hash, ref_id, features, sampler, store)
    return len(refs)
