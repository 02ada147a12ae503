"""Ray wiring of the augment and transfer jobs: precompute tasks, the sampling actor pool, the manifest.

The only module of the package that imports Ray. Everything else the jobs need is Ray-free
(plan, precompute, worker, shards): this module only decides where work runs. Stages (docs/design.md §5):

1. plan on the driver (``prepare``: validation, ids, seeds, the shards still to do);
2. precompute with Ray tasks: text features per chunk of prompts, style embedding + FiLM tables per
   reference, into the content-addressed safetensors cache (entries already there are reused);
3. sample with a Ray Data actor pool: one row per pending shard, each actor loads the models once,
   runs whole shards and writes each one's Parquet file (the shard file is the unit of resume);
4. write the run manifest.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

import ray

from ..errors import InputError
from ..progress import Progress
from .config import AugmentConfig
from .job import PreparedJob, for_cluster, prepare, write_manifest
from .lock import OutputLock
from .precompute import TEXT_CHUNK, UNCOND_KEY_TEXTS, style_task, text_chunks, text_task
from .local import worker_settings
from .worker import ShardActor

# Where the package lives: a local Ray's workers get it on PYTHONPATH, so an uninstalled checkout runs too
# (on a cluster, ``ray job submit --working-dir .`` puts the working directory there itself).
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]

STYLES_PER_TASK = 32
FITTED_STYLES_PER_TASK = 4


def connect(address: str | None, log: Callable[[str], None]) -> None:
    """Join the cluster: ``address``, else the one this job was submitted to (RAY_ADDRESS), else a new local Ray."""
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    env = {"env_vars": {"PYTHONPATH": os.pathsep.join(filter(None, [str(_PACKAGE_ROOT), os.environ.get("PYTHONPATH")])),
                        "RAY_USAGE_STATS_ENABLED": "0"}}
    if address:
        ray.init(address=address, log_to_driver=True)
        log(f"ray: connected to {address}")
    else:
        # address="local" always starts a private instance, never joins someone else's cluster.
        ray.init(address="local", include_dashboard=False, runtime_env=env, log_to_driver=True)
        log("ray: started a local instance")


def placement(cfg, n_pending: int) -> dict[str, Any]:
    """Actor count and per-actor CPUs/GPUs for this cluster; refuses a GPU request a cluster cannot meet."""
    res = ray.cluster_resources()
    cpus, gpus = float(res.get("CPU", 0)), float(res.get("GPU", 0))
    gpa = cfg.gpus_per_actor
    if gpa is None:
        gpa = 1.0 if gpus >= 1 else 0.0
    elif gpa > 0 and gpus < gpa:
        raise InputError("ray cluster", "GPU requested but not available", field="gpus_per_actor",
                         expected=f"a cluster with at least {gpa:g} GPU(s)", found=f"{gpus:g} GPUs")
    nodes = sum(1 for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0)
    if cfg.cpus_per_actor is None and gpa == 0 and nodes == 1:
        # One single-threaded actor per CPU, each reserving a share so that together they leave one CPU
        # free: every core samples (threads per actor would change float rounding, and so the bytes, with
        # the cluster's size), and Ray Data's read/write tasks still find a CPU (a pool that reserves every
        # CPU hangs). Measured: 1.19x the in-process rate end to end, where one actor managed 0.80x
        # (docs/performance.md). Only on one node: across nodes the scheduler may leave every node with
        # less than a whole free CPU, so several nodes keep one whole CPU per actor.
        actors = int(cfg.actors) if cfg.actors else max(1, int(cpus))
        cpa = max(cpus - 1.0, 0.0) / actors
    else:
        cpa = float(cfg.cpus_per_actor) if cfg.cpus_per_actor is not None else 1.0
        if cpa > max(cpus - 1, 0) and gpa == 0:
            raise InputError("ray cluster", "not enough CPUs for an actor and the read/write tasks",
                             field="cpus_per_actor", expected=f"at most {max(cpus - 1, 0):g} (one CPU stays free)",
                             found=f"{cpa:g} of {cpus:g} CPUs")
        if cfg.actors:
            actors = int(cfg.actors)
        elif gpa > 0:
            actors = max(1, int(gpus // gpa))
        else:
            # One CPU stays free: an actor pool that reserves every CPU starves Ray Data's own tasks and hangs.
            actors = max(1, int((cpus - 1) // cpa))
    if gpa == 0 and actors * cpa > cpus - 1 + 1e-9:  # shares of (C - 1) / C sum to C - 1 up to rounding
        raise InputError("ray cluster", "the actor pool would reserve every CPU", field="actors",
                         expected=f"actors × cpus_per_actor ≤ {cpus - 1:g}", found=f"{actors} × {cpa:g}")
    actors = max(1, min(actors, n_pending))
    return {"cpus": cpus, "gpus": gpus, "actors": actors, "cpus_per_actor": cpa, "gpus_per_actor": gpa,
            "device": "cuda" if gpa > 0 else "cpu"}


_text_task = ray.remote(num_cpus=1)(text_task)
_style_task = ray.remote(num_cpus=1)(style_task)


def precompute(job: PreparedJob, log: Callable[[str], None]) -> dict[str, int]:
    cfg, sampler = job.cfg, job.cfg.sampler_config()
    chunks = [texts for _, texts in text_chunks(job.plan.texts(), TEXT_CHUNK)] + [list(UNCOND_KEY_TEXTS)]
    n_tasks = max(1, min(len(chunks), int(ray.cluster_resources().get("CPU", 1)) - 1))
    per_task = -(-len(chunks) // n_tasks)
    refs = [_text_task.remote(cfg.weights, job.model_hash, chunks[i:i + per_task], job.cache, cfg.threads)
            for i in range(0, len(chunks), per_task)]
    styles = [(s.id, s.features, s.caption) for s in job.styles]
    # A reference fit costs tens of seconds a reference where f_ψ costs milliseconds: small tasks, spread over every
    # CPU, keep them all busy (4 references on 2 CPUs: 2 tasks, not 1). Each reference is computed alone
    # (precompute_style), so how they are grouped never changes a table.
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    per = (min(FITTED_STYLES_PER_TASK, max(1, -(-len(styles) // cpus))) if sampler.reference_fit_steps
           else STYLES_PER_TASK)
    refs += [_style_task.remote(cfg.weights, job.model_hash, styles[i:i + per], sampler, job.cache,
                                cfg.threads) for i in range(0, len(styles), per)]
    results = ray.get(refs)
    n_text = len(range(0, len(chunks), per_task))
    text = {k: sum(r[k] for r in results[:n_text]) for k in ("computed", "reused")}
    style = {k: sum(r[k] for r in results[n_text:]) for k in ("computed", "reused")}
    log(f"precompute: text chunks {text['computed']} computed, {text['reused']} reused; style references "
        f"{style['computed']} computed, {style['reused']} reused (cache {job.cache})")
    return {"text_chunks": text, "styles": style}


def sample(job: PreparedJob, where: dict[str, Any], log: Callable[[str], None]) -> list[dict[str, Any]]:
    cfg = job.cfg
    settings = worker_settings(job, threads=cfg.threads, device=where["device"])
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False
    ds = ray.data.from_items([{"shard": k} for k in job.pending], override_num_blocks=len(job.pending))
    ds = ds.map_batches(ShardActor, fn_constructor_kwargs={"plan": job.plan, "settings": settings}, batch_size=1,
                        compute=ray.data.ActorPoolStrategy(size=where["actors"]), num_cpus=where["cpus_per_actor"],
                        num_gpus=where["gpus_per_actor"] or None)
    summaries = []
    planned = sum(len(job.plan.shard_range(k)) for k in job.pending)
    # Ray Data's own bars are off (they count blocks, not clips); this one counts clips of this run.
    with Progress(planned, f"{job.plan.job} sampling", "clips", log=log) as progress:
        for row in ds.iter_rows():
            summary = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
            summaries.append(summary)
            progress.update(summary["rows"] + summary["errors"],
                            note=f"shard {summary['shard']}: {summary['errors']} errors" if summary["errors"] else None)
    return sorted(summaries, key=lambda s: s["shard"])


def run(cfg, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Plan, precompute, sample and record one job; returns the manifest (or the plan record when nothing was left)."""
    t0 = time.perf_counter()
    cfg = for_cluster(cfg)
    with OutputLock(cfg.out, "augment" if isinstance(cfg, AugmentConfig) else "transfer", log):
        return _run_locked(cfg, t0, log)


def _run_locked(cfg, t0: float, log: Callable[[str], None]) -> dict[str, Any]:
    job = prepare(cfg, log)
    log(f"plan: {job.record['planned']} clips in {job.plan.n_shards} shards "
        f"({len(job.finished)} already written, {len(job.pending)} to do) -> {cfg.out}")
    if not job.pending:
        log(f"nothing to do: every shard of {cfg.out} is written")
        return {"nothing_to_do": True, **job.record}
    connect(cfg.ray_address, log)
    where = placement(cfg, len(job.pending))
    log(f"cluster: {where['cpus']:g} CPUs, {where['gpus']:g} GPUs; {where['actors']} actor(s) on {where['device']}")
    t1 = time.perf_counter()
    pre = precompute(job, log)
    t2 = time.perf_counter()
    summaries = sample(job, where, log)
    t3 = time.perf_counter()
    timings = {"plan_s": job.seconds, "connect_s": t1 - t0 - job.seconds, "precompute_s": t2 - t1,
               "sample_s": t3 - t2, "total_s": t3 - t0}
    manifest = write_manifest(job, summaries, timings, {**where, "precompute": pre})
    c = manifest["counts"]
    log(f"done: {c['written']} clips written, {c['errors']} errors, {c['shards']} shards in {cfg.out} "
        f"({timings['total_s']:.1f} s, {manifest['clips_per_s']} clips/s sampling)")
    return manifest
