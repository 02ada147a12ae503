"""Helpers shared by the worker and resume tests: a small augment config and its precomputed worker settings."""
from __future__ import annotations

from hyperlora_core.pipeline.config import AugmentConfig
from hyperlora_core.pipeline.precompute import UNCOND_KEY_TEXTS, style_task, text_chunks, text_task
from hyperlora_core.pipeline.worker import WorkerSettings


def augment_config(tmp_path, corpus, **kw):
    base = dict(out=str(tmp_path / "out"), corpus=str(corpus), prompts=2, styles=2, variants=2, steps=3,
                batch_size=4, shard_size=5)
    base.update(kw)
    return AugmentConfig(**base)


def precomputed_settings(job, chunk=256):
    sampler = job.cfg.sampler_config()
    chunks = [t for _, t in text_chunks(job.plan.texts(), chunk)] + [list(UNCOND_KEY_TEXTS)]
    text_task(job.cfg.weights, job.model_hash, chunks, job.cache)
    style_task(job.cfg.weights, job.model_hash, [(s.id, s.features) for s in job.styles], sampler, job.cache)
    return WorkerSettings(out=job.cfg.out, cache=job.cache, weights=job.cfg.weights, sampler=sampler,
                          batch_size=job.cfg.batch_size, write_features=job.cfg.write_features, text_chunk=chunk,
                          scorers=job.cfg.scorers)
