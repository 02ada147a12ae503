"""The driver side of a batch job, without Ray: validate and plan before any work, record the run.

:func:`prepare` does everything that can fail on bad input before a cluster is touched — the output
URL is writable, the weights load, every prompt / style reference / source clip is read and checked,
and an output that already holds a run is the same run (same config identity and models) — then
returns the plan and the shards still to do. :func:`write_manifest` records what a run did.
"""
from __future__ import annotations

import hashlib
import json
import platform
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from schemas.clip_shard import CLIP_SHARD_VERSION
from schemas.manifest import MANIFEST_VERSION

from ..errors import InputError
from ..fileio import filesystem, read_json, write_json
from ..diffusion.schedule import DDIMSchedule
from .cache import sampler_style_key
from .config import AugmentConfig, JobConfig, TransferConfig, identity_diff
from .plan import AugmentPlan, Plan, TransferPlan
from .precompute import load_bundle
from ..shards.write import (ERRORS_DIR, MANIFEST_FILE, PLAN_FILE, SHARD_DIR, check_writable, errored_shards,
                            errors_url, file_exists, finished_shards, parquet_rows, remove_file, shard_url)
from .sources import StyleRef, load_prompts, load_sources, load_styles

NO_STYLES = "none"  # style_source that means: text only, the unstylized backbone
REPO = Path(__file__).resolve().parents[2]


def join(url: str, name: str) -> str:
    return f"{str(url).rstrip('/')}/{name}"


def cache_url(cfg: JobConfig) -> str:
    return cfg.cache_dir()


_PATH_KEYS = ("out", "cache", "corpus", "weights", "scorers", "style_source", "prompt_source", "source")


def for_cluster(cfg: JobConfig) -> JobConfig:
    """The config as every Ray process must see it: local paths made absolute (workers may run in
    another directory), and ``memory://`` refused (each process has its own, so shards would vanish)."""
    changes = {}
    for key in _PATH_KEYS:
        value = getattr(cfg, key, None)
        if not isinstance(value, str) or value in ("embedded", NO_STYLES):
            continue
        if value.startswith("memory://"):
            raise InputError(value, "memory:// cannot be shared between Ray processes", field=key,
                             expected="a local path or a shared filesystem URL (s3://, gs://, file://...)",
                             found="an in-process memory filesystem")
        if "://" not in value and not Path(value).is_absolute():
            changes[key] = str(Path(value).resolve())
    return cfg.replace(**changes) if changes else cfg


def code_version() -> str:
    """The package version, plus the git commit when the code runs from a checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("hyperlora")
    except PackageNotFoundError:
        v = "unknown"
    try:
        sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
        return f"{v}+g{sha}" + (".dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return v


@dataclass
class PreparedJob:
    kind: str
    cfg: JobConfig
    plan: Plan
    styles: list[StyleRef]
    model_hash: str
    record: dict[str, Any]
    pending: list[int]
    finished: set[int]
    skipped_inputs: list[InputError] = field(default_factory=list)
    seconds: float = 0.0
    scorer_hash: str | None = None

    @property
    def cache(self) -> str:
        return cache_url(self.cfg)


def style_labels(cfg: JobConfig) -> list[str] | None:
    """``cfg.style_labels`` resolved: named styles, or the seen / unseen styles of a 100STYLE-layout source."""
    spec = cfg.style_labels
    if spec is None:
        return None
    if spec not in ("seen", "unseen"):
        return [name.strip() for name in spec.split(",") if name.strip()]
    from ..data import Style100

    root = Path(cfg.corpus) / "100style" if cfg.style_source == "embedded" else Path(cfg.style_source)
    if not root.is_dir():
        raise InputError(str(root), "no 100STYLE directory for style_labels", field="style_labels",
                         expected="a 100STYLE-layout style source with unseen_styles.txt", found=spec)
    data = Style100(root)
    unseen = set(data.unseen_styles())
    if not unseen:
        raise InputError(str(root), "no unseen styles listed", field="style_labels",
                         expected="unseen_styles.txt naming the held-out styles", found="none")
    return sorted(unseen) if spec == "unseen" else [s for s in data.styles() if s not in unseen]


def check_sampler_fits_schedule(sampler, bundle, weights: str) -> None:
    """Refuse sampler settings the bundle's noise schedule cannot take (too many steps, an offset past the
    last level) before Ray starts or ``plan.json`` pins them."""
    schedule = DDIMSchedule.from_config(bundle.config.diffusion, sampler.steps_offset)
    n = schedule.num_train_steps
    if sampler.steps > n:
        raise InputError("sampler.steps", "more DDIM steps than the model's noise schedule has levels",
                         expected=f"1..{n} (the schedule of {weights})", found=str(sampler.steps))
    first = (sampler.steps - 1) * (n // sampler.steps) + sampler.steps_offset
    if first >= n:
        raise InputError("sampler.steps_offset", "the offset pushes the first DDIM timestep past the last level",
                         expected=f"an offset <= {n - 1 - (sampler.steps - 1) * (n // sampler.steps)} for "
                                  f"{sampler.steps} steps over {n} levels", found=str(sampler.steps_offset))


def prepare(cfg: JobConfig, log: Callable[[str], None] = print) -> PreparedJob:
    """Validate everything, build the plan, reconcile with what ``cfg.out`` already holds."""
    started = time.perf_counter()
    kind = "augment" if isinstance(cfg, AugmentConfig) else "transfer"
    if not isinstance(cfg, (AugmentConfig, TransferConfig)):
        raise TypeError(f"prepare: expected an AugmentConfig or TransferConfig, found {type(cfg).__name__}")
    sampler = cfg.sampler_config()
    check_writable(cfg.out)
    check_writable(cache_url(cfg))
    bundle = load_bundle(cfg.weights)
    check_sampler_fits_schedule(sampler, bundle, cfg.weights)
    model_hash = bundle.content_hash()
    scorer_hash = scorer_content_hash(cfg.scorers, bundle.text_encoder)
    if cfg.style_source == NO_STYLES:
        styles, bad = [], []
    else:
        styles, bad = load_styles(cfg.style_source, cfg.style_split, cfg.styles, corpus=cfg.corpus,
                                  min_frames=cfg.min_style_frames, skip_bad=cfg.skip_bad_inputs, log=log,
                                  labels=style_labels(cfg))
    keys = [sampler_style_key(model_hash, s.features, sampler, s.caption) for s in styles]
    counts: dict[str, int]
    if isinstance(cfg, AugmentConfig):
        prompts = load_prompts(cfg.prompt_source, cfg.prompt_split, cfg.prompts, corpus=cfg.corpus, log=log)
        plan: Plan = AugmentPlan(prompts, styles, cfg.variants, seed=cfg.seed, frames=cfg.frames,
                                 default_frames=cfg.default_frames,
                                 include_unstylized=cfg.include_unstylized or not styles,
                                 shard_size=cfg.shard_size, style_keys=keys, pairing=cfg.pairing)
        counts = {"prompts": len(prompts), "styles": len(plan.styles), "variants": cfg.variants}
    else:
        sources, bad_sources = load_sources(cfg.source, cfg.source_split, cfg.sources, corpus=cfg.corpus,
                                            min_frames=cfg.min_style_frames, skip_bad=cfg.skip_bad_inputs, log=log)
        bad = list(bad) + list(bad_sources)
        plan = TransferPlan(sources, styles, text=cfg.text, shard_size=cfg.shard_size, style_keys=keys,
                            include_unstylized=not styles)
        counts = {"sources": len(sources), "styles": len(plan.styles)}
        silent = plan.sources_without_text()
        if silent:
            # Not an error (restyling motion alone is a use), but never silent: say it and record it.
            counts["sources_without_text"] = len(silent)
            log(f"note: {len(silent)} of {len(sources)} sources have no caption and no --text was given "
                f"(e.g. {', '.join(silent[:3])}); they are restyled under the empty prompt")
    inputs = {"styles": _digest_items((s.id, s.label, _array_digest(s.features)) for s in styles)}
    if isinstance(plan, AugmentPlan):
        inputs["prompts"] = _digest_items((p.id, p.text, p.frames) for p in prompts)
    else:
        inputs["sources"] = _digest_items((s.id, s.caption, s.frames) for s in sources)
    inputs["planned"] = len(plan)
    record = {"schema_version": CLIP_SHARD_VERSION, "job": kind, "identity": cfg.identity(), "inputs": inputs,
              "model_hash": model_hash, "scorer_hash": scorer_hash, "planned": len(plan), "shards": plan.n_shards,
              "shard_size": plan.shard_size, **counts, "skipped_inputs": [str(e) for e in bad]}
    plan_url = join(cfg.out, PLAN_FILE)
    existing = read_json(plan_url, what="a JSON object written by a hyperlora job")
    finished = finished_shards(cfg.out)  # listed once: writing plan.json below adds no shard
    if existing is None and finished:
        # Shards but no plan.json (deleted by hand): rebuild it only if the shards are this run's.
        diff = _unplanned_shards_differ(cfg.out, plan, min(finished), model_hash, sampler)
        if diff:
            raise InputError(plan_url, "the output holds shards of a different run and no plan.json",
                             expected="the config and models that wrote them, or a new --out",
                             found="; ".join(diff))
        log(f"{plan_url} was missing: rebuilt after checking the written shards' clip ids, model hash and sampler")
    if existing is not None:
        diff = identity_diff(existing.get("identity", {}), record["identity"])
        if existing.get("job") != kind:
            diff.insert(0, f"job: {existing.get('job')} -> {kind}")
        for key, value in (("model_hash", model_hash), ("scorer_hash", scorer_hash)):
            if existing.get(key) != value:
                diff.append(f"{key}: {existing.get(key)} -> {value}")
        # The inputs' content, not only their paths: the same file name with other lines or arrays
        # would otherwise write new clips under old ids (plans of older versions carry no "inputs").
        for key, value in inputs.items():
            old = (existing.get("inputs") or {}).get(key, value)
            if old != value:
                what = "planned clips" if key == "planned" else f"{key} content (sha256)"
                diff.append(f"{what}: {old} -> {value}")
        if diff:
            raise InputError(plan_url, "the output already holds a different run",
                             expected="the same config and models to resume, or a new --out",
                             found="; ".join(diff))
    else:
        write_json(plan_url, record)
    stray = sorted(k for k in finished if k >= plan.n_shards)
    if stray:
        raise InputError(join(cfg.out, SHARD_DIR), "shards outside the plan", expected=f"indices < {plan.n_shards}",
                         found=", ".join(map(str, stray[:5])))
    damaged = _damaged_shards(cfg.out, plan, finished)
    if damaged:
        log(f"redoing {len(damaged)} damaged shards (unreadable, or rows + error rows != planned clips): "
            + "; ".join(f"{k}: {why}" for k, why in sorted(damaged.items())[:5]) + (" ..." if len(damaged) > 5 else ""))
        for k in damaged:
            remove_file(shard_url(cfg.out, k))
            remove_file(errors_url(cfg.out, k))
        finished = finished - set(damaged)
    errored = set(errored_shards(cfg.out)) & set(range(plan.n_shards))
    retried = sorted(errored & finished) if cfg.retry_errors else []
    pending = sorted({k for k in range(plan.n_shards) if k not in finished} | set(retried))
    if retried:
        log(f"retrying {len(retried)} shards with failed clips: {', '.join(map(str, retried[:10]))}"
            + (" ..." if len(retried) > 10 else ""))
    finished = finished - set(retried)
    for err in bad:
        log(f"skipped input: {err}")
    return PreparedJob(kind, cfg, plan, styles, model_hash, record, pending, finished, list(bad),
                       time.perf_counter() - started, scorer_hash)


def _array_digest(arr) -> str:
    a = np.ascontiguousarray(arr, dtype=np.float32)
    return hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()


def _digest_items(items) -> str:
    """sha256 of the items' JSON lines, in order: what a resume compares to know its inputs are unchanged."""
    h = hashlib.sha256()
    for item in items:
        h.update((json.dumps(list(item)) + "\n").encode("utf-8"))
    return h.hexdigest()


def _unplanned_shards_differ(out: str, plan: Plan, k: int, model_hash: str, sampler) -> list[str]:
    """What finished shard ``k`` says that this plan does not (clip ids, seeds, model hash, sampler)."""
    from ..shards.read import read_columns

    if k >= plan.n_shards:
        return [f"shard {k} is outside this plan's {plan.n_shards} shards"]
    cols = read_columns(shard_url(out, k), ["clip_id", "seed", "model_hash", "sampler"])
    diff = []
    planned = {t.clip_id: t.seed for t in plan.shard_tasks(k)}
    unknown = [i for i in cols["clip_id"] if i not in planned]
    if unknown:
        diff.append(f"shard {k} holds {len(unknown)} clip ids this plan does not (e.g. {unknown[0]}): other "
                    "prompts, styles or variants")
    reseeded = [(i, s) for i, s in zip(cols["clip_id"], cols["seed"]) if i in planned and planned[i] != s]
    if reseeded:
        diff.append(f"seed of clip {reseeded[0][0]}: {reseeded[0][1]} -> {planned[reseeded[0][0]]}")
    if set(cols["model_hash"]) - {model_hash}:
        diff.append(f"model_hash: {sorted(set(cols['model_hash']))[0]} -> {model_hash}")
    want = json.dumps(sampler.to_dict(), sort_keys=True)
    if set(cols["sampler"]) - {want}:
        diff.append(f"sampler: {sorted(set(cols['sampler']))[0]} -> {want}")
    return diff


def _damaged_shards(out: str, plan: Plan, finished: set[int]) -> dict[int, str]:
    """Finished shards whose files do not add up: a resume trusts content (footers), not names."""
    damaged = {}
    for k in sorted(finished):
        planned = len(plan.shard_range(k))
        rows = parquet_rows(shard_url(out, k))
        if rows is None:
            damaged[k] = "unreadable shard file"
            continue
        errors = parquet_rows(errors_url(out, k)) if file_exists(errors_url(out, k)) else 0
        if errors is None:
            damaged[k] = "unreadable errors file"
        elif rows + errors != planned:
            damaged[k] = f"{rows} rows + {errors} error rows, {planned} planned"
        else:
            why = _clip_ids_differ(out, plan, k, errors > 0)
            if why:
                damaged[k] = why
    return damaged


def _clip_ids_differ(out: str, plan: Plan, k: int, has_errors: bool) -> str | None:
    """Why shard ``k``'s rows are not the plan's clips, or None. Reading the column also verifies its
    pages' checksums, so a shard whose ids were damaged in place is caught here too."""
    from ..shards.read import read_columns

    try:
        ids = read_columns(shard_url(out, k), ["clip_id"])["clip_id"]
        if has_errors:
            ids += read_columns(errors_url(out, k), ["clip_id"])["clip_id"]
    except InputError as err:
        return f"unreadable clip ids ({err.problem})"
    planned = {t.clip_id for t in plan.shard_tasks(k)}
    if set(ids) != planned or len(ids) != len(planned):
        stray = sorted(set(ids) - planned)
        return (f"clip ids differ from the plan (e.g. {stray[0]} is not planned in shard {k})" if stray
                else f"clip ids differ from the plan ({len(ids)} rows, {len(set(ids))} distinct, {len(planned)} planned)")
    return None


def scorer_content_hash(scorers: str, text_encoder: Any = None) -> str | None:
    """Load the job's scorers once before any work (a bad directory fails here) and return their hash."""
    from ..judges.scorer import ClipScorer, resolve_scorers

    path = resolve_scorers(scorers)
    return None if path is None else ClipScorer.load(path, text_encoder=text_encoder).content_hash


def count_rows(url: str) -> int:
    """Rows of every Parquet file under ``url`` (footers only)."""
    import pyarrow.parquet as pq

    fs, path = filesystem(url)
    if not fs.exists(path):
        return 0
    total = 0
    for p in sorted(fs.glob(f"{path.rstrip('/')}/shard-*.parquet")):
        with fs.open(p, "rb") as f:
            total += pq.ParquetFile(f).metadata.num_rows
    return total


def write_manifest(job: PreparedJob, summaries: list[dict[str, Any]], timings: dict[str, float],
                   cluster: dict[str, Any]) -> dict[str, Any]:
    """Write ``manifest.json``: config, model hash, code version, counts over the whole output, timings."""
    out = job.cfg.out
    written = count_rows(join(out, SHARD_DIR))
    errors = count_rows(join(out, ERRORS_DIR))
    sampled = sum(s["rows"] for s in summaries)
    sample_s = timings.get("sample_s") or 0.0
    doc = {
        "schema_version": MANIFEST_VERSION, "clip_shard_version": CLIP_SHARD_VERSION, "job": job.kind,
        "config": job.cfg.to_dict(), "model_hash": job.model_hash, "scorer_hash": job.scorer_hash,
        "code_version": code_version(),
        "python": platform.python_version(),
        "counts": {"planned": job.record["planned"], "written": written, "errors": errors,
                   "shards": job.plan.n_shards, "shards_skipped": len(job.finished),
                   "shards_run": len(summaries), "clips_this_run": sampled,
                   "skipped_inputs": len(job.skipped_inputs)},
        "timings": {k: round(v, 3) for k, v in timings.items()},
        "clips_per_s": round(sampled / sample_s, 3) if sample_s > 0 else None,
        # Busy time only (sum over shards of each shard's own wall time): throughput without actor start-up.
        "clips_per_actor_s": round(sampled / busy, 3) if (busy := sum(s["seconds"] for s in summaries)) > 0 else None,
        # "device" is what ran (from the shards' own summaries), not what was asked for.
        "cluster": {**cluster, "device_requested": cluster.get("device"),
                    "device": "+".join(sorted({s["device"] for s in summaries if s.get("device")}))
                    or cluster.get("device")},
        "shards_this_run": summaries,
        "skipped_inputs": [str(e) for e in job.skipped_inputs],
    }
    write_json(join(out, MANIFEST_FILE), doc)
    return doc
