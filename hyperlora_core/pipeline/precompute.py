"""Precompute (docs/design.md §5 step 2): text features per prompt chunk, style entry per reference.

The job wraps these in Ray tasks; they are plain functions of a model bundle so they run (and are
tested) without Ray. Each writes its result into the :class:`~.cache.TensorCache` under a content key
and does nothing when the entry is already there.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
import torch

from ..diffusion.config import SamplerConfig
from ..diffusion.generate import (encode_style_refs, fitted_references, make_sampler, style_film_tables,
                                 with_hypernetwork_tail)
from ..errors import InputError
from .cache import STYLE, TEXT, TensorCache, sampler_style_key, text_key

TEXT_CHUNK = 256  # prompts per cached text-feature file
UNCOND_KEY_TEXTS = ("",)  # the classifier-free-guidance "empty prompt" is cached like a chunk of one


def load_bundle(weights: str):
    """The model bundle named by a job config: ``"embedded"`` (shipped) or a bundle directory."""
    from ..models.bundle import ModelBundle
    from ..weights import load_embedded_bundle

    if weights == "embedded":
        return load_embedded_bundle().eval()
    return ModelBundle.load(weights).eval()


def chunk_of(index: int, chunk_size: int) -> tuple[int, int]:
    """(chunk, row in it) of the plan's text ``index``: the one rule the driver's precompute and the worker share."""
    return divmod(int(index), int(chunk_size))


def chunk_texts(texts: Sequence[str], chunk: int, chunk_size: int) -> list[str]:
    """The texts of chunk ``chunk`` (whose cache key is ``text_key(model_hash, these texts)``)."""
    return list(texts[chunk * chunk_size:(chunk + 1) * chunk_size])


def text_chunks(texts: Sequence[str], chunk_size: int = TEXT_CHUNK) -> list[tuple[int, list[str]]]:
    """(chunk index, texts) pairs in order; chunk c holds texts [c·size, (c+1)·size)."""
    return [(c, chunk_texts(texts, c, chunk_size)) for c in range(-(-len(texts) // chunk_size))]


@torch.no_grad()
def precompute_text_chunk(bundle, model_hash: str, texts: Sequence[str], cache: TensorCache) -> tuple[str, bool]:
    """Encode one chunk of prompts (tokens [n, L, E], mask [n, L]) into the cache; returns (key, computed)."""
    key = text_key(model_hash, texts)
    if cache.valid(TEXT, key):  # a damaged or older entry is recomputed
        return key, False
    tok, mask = bundle.text_encoder.encode(list(texts))
    cache.put(TEXT, key, {"tokens": torch.as_tensor(tok).float(), "mask": torch.as_tensor(mask).bool()},
              {"texts": str(len(texts)), "model_hash": model_hash})
    return key, True


@torch.no_grad()
def precompute_style(bundle, model_hash: str, ref_id: str, features: np.ndarray, sampler: SamplerConfig,
                     cache: TensorCache, caption: str | None = None) -> tuple[str, bool]:
    """f_θ embedding [S] and stylized FiLM tables [K, F, 2W] of one reference (its ``caption`` where known, for a
    reference fit) into the cache; returns (key, computed).

    With ``reference_fit_until`` < 1 the entry is the whole fit's tables with f_ψ's spliced in after the fitted steps,
    and the whole fit is cached under its own key as well: the fit does not depend on ``until``, so a run at another
    fraction (or at 1) reuses it and only re-splices, which costs one pass of f_ψ instead of a fit."""
    key = sampler_style_key(model_hash, features, sampler, caption)
    if cache.valid(STYLE, key):
        return key, False
    spliced = bool(sampler.reference_fit_steps) and sampler.fitted_steps() < sampler.steps
    if spliced:
        whole_cfg = dataclasses.replace(sampler, reference_fit_until=1.0)
        whole_key, _ = precompute_style(bundle, model_hash, ref_id, features, whole_cfg, cache, caption)
        whole = cache.get(STYLE, whole_key)
        emb = whole["embedding"][None]
        table = with_hypernetwork_tail(make_sampler(bundle, sampler), whole["film"][None], emb)
    else:
        try:
            emb = encode_style_refs(bundle, [features])
        except ValueError as exc:
            raise InputError(f"style reference {ref_id!r}", "cannot encode", found=str(exc)) from None
        table = style_film_tables(bundle, make_sampler(bundle, sampler), [features], emb, [caption])
    gate = {}
    if sampler.reference_fit_steps and sampler.reference_fit_gate:  # say which way the gate sent this reference
        gate = {"reference_fit_gate": "fitted" if bool(fitted_references(bundle, sampler, emb)[0]) else "f_psi"}
    cache.put(STYLE, key, {"embedding": emb[0].float(), "film": table[0].float()},
              {"id": ref_id, "model_hash": model_hash, "steps": str(sampler.steps),
               **({"reference_fit_steps": str(sampler.reference_fit_steps)} if sampler.reference_fit_steps else {}),
               **({"reference_fit_until": repr(float(sampler.reference_fit_until))} if spliced else {}), **gate})
    return key, True


def _tally(flags: list[bool]) -> dict[str, int]:
    return {"computed": sum(flags), "reused": len(flags) - sum(flags)}


def text_task(weights: str, model_hash: str, chunks: list[list[str]], cache: str, threads: int = 1) -> dict[str, int]:
    """Body of one text precompute task: cache each chunk; returns how many were computed and reused."""
    torch.set_num_threads(max(1, int(threads)))
    store = TensorCache(cache)
    if all(store.valid(TEXT, text_key(model_hash, texts)) for texts in chunks):
        return _tally([False] * len(chunks))  # a rerun: no need to load the models at all
    bundle = load_bundle(weights)
    return _tally([precompute_text_chunk(bundle, model_hash, texts, store)[1] for texts in chunks])


def style_task(weights: str, model_hash: str, refs: list[tuple], sampler: SamplerConfig,
               cache: str, threads: int = 1) -> dict[str, int]:
    """Body of one style precompute task: cache each (id, features[, caption]) reference; returns computed / reused
    counts."""
    torch.set_num_threads(max(1, int(threads)))
    store = TensorCache(cache)
    refs = [(r[0], r[1], r[2] if len(r) > 2 else None) for r in refs]
    keys = [sampler_style_key(model_hash, f, sampler, cap) for _, f, cap in refs]
    if all(store.valid(STYLE, k) for k in keys):
        return _tally([False] * len(refs))
    bundle = load_bundle(weights)
    return _tally([precompute_style(bundle, model_hash, ref_id, f, sampler, store, cap)[1] for ref_id, f, cap in refs])
