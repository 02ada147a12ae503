"""Pipeline figures (issue "Performance" 3, 5, 6): Ray end to end vs in process, growth, peak memory.

The in-process baseline runs the same plan through the same shard worker the Ray actors run (sampling,
metrics, scorer columns and the Parquet write), in this process with all its torch threads, after the
same precompute: what a user would get from one process with no Ray. The Ray run is the real job
(``ray_runner.run``) on a local cluster; its start-up (connect, plan, precompute) is reported apart from
sampling. Each variant writes its own output folder.
"""
from __future__ import annotations

import resource
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..pipeline.config import AugmentConfig
from ..pipeline.job import prepare
from ..pipeline.plan import AugmentPlan
from ..pipeline.local import local_worker
from ..pipeline.sources import Prompt, StyleRef
from .timing import emit


@dataclass(frozen=True)
class PipelineBench:
    prompts: int = 16
    styles: int = 13  # 16 × 13 = 208 clips: the issue asks for at least 200
    steps: int = 20
    corpus: str = "out/corpus"
    # Ray placements to compare (config overrides): threads change float rounding, so only one thread
    # per actor keeps a clip's bytes independent of the cluster; two actors on half a CPU each use both cores.
    variants: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = (
        ("ray_1actor_1thread", (("actors", 1), ("threads", 1))),
        ("ray_1actor_2threads", (("actors", 1), ("threads", 2))),
        ("ray_2actors_1thread", (("actors", 2), ("cpus_per_actor", 0.5), ("threads", 1))),
    )


def _config(out: Path, b: PipelineBench, **kw) -> AugmentConfig:
    return AugmentConfig(out=str(out), corpus=str(Path(b.corpus).resolve()), prompts=b.prompts, styles=b.styles,
                         steps=b.steps, scorers="embedded", **kw)


def in_process(out: Path, b: PipelineBench) -> dict:
    cfg = _config(out, b)
    t0 = time.perf_counter()
    job = prepare(cfg, log=lambda _: None)
    worker = local_worker(job, threads=torch.get_num_threads())
    t1 = time.perf_counter()
    clips = sum(worker.run_shard(k)["rows"] for k in job.pending)
    t2 = time.perf_counter()
    return {"clips": clips, "startup_s": t1 - t0, "sample_s": t2 - t1, "total_s": t2 - t0}


def ray_job(out: Path, b: PipelineBench, overrides: dict) -> dict:
    from ..pipeline.ray_runner import run

    t0 = time.perf_counter()
    manifest = run(_config(out, b, **overrides), log=lambda _: None)
    total = time.perf_counter() - t0
    tm = manifest["timings"]
    actor_rss = [s.get("peak_rss_mb") for s in manifest.get("shards_this_run", []) if s.get("peak_rss_mb")]
    return {"clips": manifest["counts"]["written"], "startup_s": tm["connect_s"] + tm["plan_s"] + tm["precompute_s"],
            "sample_s": tm["sample_s"], "total_s": total, "actor_peak_rss_mb": max(actor_rss, default=None)}


def plan_growth() -> list[dict]:
    """Plan construction and last-shard planning for growing cross products (never a list of pairs)."""
    rows = []
    for n_prompts, n_styles in ((10, 1), (100, 1), (1000, 1), (44970, 100)):
        prompts = [Prompt(f"p{i}", "a person walks", 120, "bench") for i in range(n_prompts)]
        styles = [StyleRef(f"s{i}", None, torch.zeros(1).numpy(), "bench") for i in range(n_styles)]
        t0 = time.perf_counter()
        plan = AugmentPlan(prompts, styles, 1, seed=0, shard_size=64)
        plan.shard_tasks(plan.n_shards - 1)
        rows.append({"pairs": n_prompts * n_styles, "plan_s": round(time.perf_counter() - t0, 4)})
    return rows


def precompute_growth(corpus: str, steps: int) -> list[dict]:
    """Precompute seconds for growing numbers of prompts and of styles (each cached once: linear in each,
    never in their product). The bundle is loaded once beforehand so the figures are the per-item work."""
    from ..pipeline.precompute import load_bundle, precompute_style, precompute_text_chunk
    from ..pipeline.cache import TensorCache
    from ..pipeline.sources import load_styles
    from ..diffusion import SamplerConfig

    bundle = load_bundle("embedded")
    model_hash = bundle.content_hash()
    styles, _ = load_styles("embedded", corpus=corpus, log=lambda _: None)
    sampler = SamplerConfig(steps=steps)
    rows = []
    with tempfile.TemporaryDirectory(prefix="hyperlora-bench-pre-") as tmp:
        precompute_text_chunk(bundle, model_hash, ["warm up"], TensorCache(f"{tmp}/warm"))  # loads the text encoder
        for n in (16, 64, 256):
            store = TensorCache(f"{tmp}/text{n}")
            t0 = time.perf_counter()
            precompute_text_chunk(bundle, model_hash, [f"a person walks and waves, take {i}" for i in range(n)], store)
            rows.append({"what": "prompts", "n": n, "seconds": round(time.perf_counter() - t0, 3)})
        for n in (1, 4, 16):
            store = TensorCache(f"{tmp}/style{n}")
            t0 = time.perf_counter()
            for ref in (styles * 16)[:n]:
                precompute_style(bundle, model_hash, ref.id, ref.features, sampler, store)
            rows.append({"what": "styles", "n": n, "seconds": round(time.perf_counter() - t0, 3)})
    return rows


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(b: PipelineBench = PipelineBench()) -> list[dict]:
    ctx = {"prompts": b.prompts, "styles": b.styles, "steps": b.steps, "cpus": torch.get_num_threads()}
    rows = []
    results: dict[str, dict] = {}
    baseline: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="hyperlora-bench-") as tmp:
        # In-process runs first and last, the Ray variants between: a drift of the machine shows as a
        # difference between the two baselines (both are printed).
        baseline.append(in_process(Path(tmp) / "inproc0", b))
        for name, overrides in b.variants:
            results[name] = ray_job(Path(tmp) / name, b, dict(overrides))
        baseline.append(in_process(Path(tmp) / "inproc1", b))

    def rates(r: dict) -> dict:
        r = {k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()}
        r["clips_per_s_total"] = round(r["clips"] / r["total_s"], 3)
        r["clips_per_s_sampling"] = round(r["clips"] / r["sample_s"], 3)
        return r

    baseline = [rates(r) for r in baseline]
    base_total = sum(r["clips_per_s_total"] for r in baseline) / len(baseline)
    base_sampling = sum(r["clips_per_s_sampling"] for r in baseline) / len(baseline)
    for name, r in results.items():
        r = rates(r)
        rows.append(emit("ray_over_in_process", **ctx, variant=name, goal=">= 0.85",
                         end_to_end=round(r["clips_per_s_total"] / base_total, 3),
                         sampling=round(r["clips_per_s_sampling"] / base_sampling, 3), ray=r, in_process=baseline))
    rows.append(emit("plan_growth", rows=plan_growth()))
    rows.append(emit("precompute_growth", steps=b.steps, rows=precompute_growth(b.corpus, b.steps)))
    rows.append(emit("peak_rss_driver_mb", value=round(peak_rss_mb(), 1),
                     note="this process (the in-process runs' models and the Ray driver); each actor's peak is "
                          "peak_rss_mb in the run manifest's shards_this_run"))
    return rows
