"""A prepared job's precompute and shard worker in this process, without Ray (docs/design.md §5).

The same task bodies and worker the Ray job runs (:mod:`.ray_runner`), for what must run in one
process: the benchmarks' in-process baseline and tests that stop a job's driver at a chosen point.
"""
from __future__ import annotations

from typing import Callable

from .job import PreparedJob
from .precompute import TEXT_CHUNK, UNCOND_KEY_TEXTS, style_task, text_chunks, text_task
from .worker import ShardWorker, WorkerSettings


def worker_settings(job: PreparedJob, *, threads: int, device: str = "cpu") -> WorkerSettings:
    """What every sampler worker of ``job`` is given (the Ray actors and an in-process worker alike)."""
    cfg = job.cfg
    return WorkerSettings(out=cfg.out, cache=job.cache, weights=cfg.weights, sampler=cfg.sampler_config(),
                          batch_size=cfg.batch_size, write_features=cfg.write_features, text_chunk=TEXT_CHUNK,
                          threads=threads, device=device, scorers=cfg.scorers)


def precompute_here(job: PreparedJob) -> None:
    """Cache the job's text features and style entries from this process (the Ray job uses tasks)."""
    cfg = job.cfg
    chunks = [t for _, t in text_chunks(job.plan.texts(), TEXT_CHUNK)] + [list(UNCOND_KEY_TEXTS)]
    text_task(cfg.weights, job.model_hash, chunks, job.cache)
    style_task(cfg.weights, job.model_hash, [(s.id, s.features, s.caption) for s in job.styles], cfg.sampler_config(),
               job.cache)


def local_worker(job: PreparedJob, *, threads: int = 1, log: Callable[[str], None] = lambda _: None) -> ShardWorker:
    """Precompute ``job`` here and return a worker for its shards (``worker.run_shard(k)``)."""
    precompute_here(job)
    return ShardWorker(job.plan, worker_settings(job, threads=threads), log=log)
