"""Sample and write one shard (docs/design.md §5 steps 3–4): the body of the job's actor, without Ray.

A :class:`ShardWorker` loads the model bundle once, then for each shard index: takes the shard's
clip tasks from the plan, reads their precomputed text features and style entries from the cache,
samples them in batches of ``batch_size`` (a batch may mix styles and lengths), turns each clip into
joints, embeddings and metrics, and writes the shard's Parquet file (plus an errors file when some
clips failed) under the output URL. A batch that raises is retried clip by clip, so one bad clip
costs only itself; every clip ends up either as a row or as an error row, never lost.

The shard's content depends only on the plan, the models and the settings — not on which worker
runs it or how many there are.
"""
from __future__ import annotations

import dataclasses
import json
import resource
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from ..diffusion.config import SamplerConfig
from ..diffusion.generate import GenerationResult, TextFeatures, generate, make_sampler
from ..diffusion.inversion import transfer
from ..errors import InputError
from ..motion.metrics import clip_metrics
from ..motion.skeleton import FPS
from .cache import STYLE, TEXT, TensorCache, text_key
from .plan import ClipTask, Plan
from .precompute import TEXT_CHUNK, UNCOND_KEY_TEXTS, chunk_of, chunk_texts, load_bundle
from ..shards.write import (build_errors_table, build_shard_table, errors_url, file_exists, remove_file, shard_url,
                     write_table_atomic)
from .sources import read_source_features


@dataclass(frozen=True)
class WorkerSettings:
    out: str
    cache: str
    weights: str
    sampler: SamplerConfig
    batch_size: int = 16
    write_features: bool = True
    text_chunk: int = TEXT_CHUNK
    threads: int = 1
    device: str = "cpu"
    scorers: str | None = None  # JobConfig.scorers: "embedded", a directory, or "none"/None


class _ClipFailure(Exception):
    def __init__(self, stage: str, reason: str):
        super().__init__(reason)
        self.stage = stage


class ShardWorker:
    """Holds the models and LRU caches of one actor; :meth:`run_shard` does one shard end to end."""

    def __init__(self, plan: Plan, settings: WorkerSettings, log: Callable[[str], None] | None = None):
        torch.set_num_threads(max(1, int(settings.threads)))
        self.plan, self.settings = plan, settings
        self.device = torch.device(settings.device)
        self.bundle = load_bundle(settings.weights).to(self.device)
        self.model_hash = self.bundle.content_hash()
        self.scorer = self._load_scorer(settings.scorers)
        self.cache = TensorCache(settings.cache)
        self.sampler_json = json.dumps(settings.sampler.to_dict(), sort_keys=True)
        self.sampler = make_sampler(self.bundle, settings.sampler)  # built once, reused by every batch
        self._texts = plan.texts()
        self._text_lru: OrderedDict[int, tuple[torch.Tensor, torch.Tensor]] = OrderedDict()
        self._style_lru: OrderedDict[int, dict[str, torch.Tensor]] = OrderedDict()
        uncond = self.cache.get(TEXT, text_key(self.model_hash, UNCOND_KEY_TEXTS))
        self._uncond = (uncond["tokens"], uncond["mask"])
        self.log = log or (lambda line: None)

    def _load_scorer(self, scorers: str | None):
        from ..judges.scorer import ClipScorer, resolve_scorers

        path = resolve_scorers(scorers)
        if path is None:
            return None
        scorer = ClipScorer.load(path, text_encoder=self.bundle.text_encoder)
        scorer.classifier.model.to(self.device)
        scorer.text.model.to(self.device)
        return scorer

    def _scores(self, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        feats = [r["_features"] for r in rows]
        return self.scorer.score(feats, [r["prompt"] for r in rows], [r["style_label"] for r in rows])

    # ------------------------------------------------------------------ cached inputs
    def _text(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        size = self.settings.text_chunk
        c, row = chunk_of(index, size)
        if c not in self._text_lru:
            entry = self.cache.get(TEXT, text_key(self.model_hash, chunk_texts(self._texts, c, size)))
            self._text_lru[c] = (entry["tokens"], entry["mask"])
            while len(self._text_lru) > 8:
                self._text_lru.popitem(last=False)
        self._text_lru.move_to_end(c)
        tok, mask = self._text_lru[c]
        return tok[row], mask[row]

    def _style(self, slot: int) -> dict[str, torch.Tensor] | None:
        key = self.plan.styles[slot].cache_key
        if key is None:
            return None
        if slot not in self._style_lru:
            self._style_lru[slot] = self.cache.get(STYLE, key)
            while len(self._style_lru) > 64:
                self._style_lru.popitem(last=False)
        self._style_lru.move_to_end(slot)
        return self._style_lru[slot]

    def _inputs(self, task: ClipTask) -> dict[str, Any]:
        try:
            tok, mask = self._text(task.text_index)
            style = self._style(task.style)
            locator = self.plan.source_locator(task)
            source = None if locator is None else read_source_features(locator)
        except (InputError, OSError, ValueError) as exc:
            raise _ClipFailure("input", str(exc)) from None
        return {"tok": tok, "mask": mask, "style": style, "source": source}

    # ------------------------------------------------------------------ sampling
    def _sample(self, tasks: list[ClipTask], inputs: list[dict[str, Any]]) -> GenerationResult:
        B = len(tasks)
        tok = torch.stack([x["tok"] for x in inputs])
        mask = torch.stack([x["mask"] for x in inputs])
        u_tok, u_mask = self._uncond
        ref = [x["style"] for x in inputs]
        film_shape = next((r["film"].shape for r in ref if r is not None), None)
        styled = torch.tensor([r is not None for r in ref], dtype=torch.bool)
        emb = torch.zeros((B, int(self.bundle.config.style_encoder.style_dim)))
        film = None if film_shape is None else torch.zeros((B,) + tuple(film_shape))
        for b, r in enumerate(ref):
            if r is not None:
                emb[b] = r["embedding"]
                film[b] = r["film"]
        texts = [t.prompt for t in tasks]
        common = dict(style_embeddings=emb, film_tables=film, style_mask=styled,
                      text_features=TextFeatures(tok, mask, u_tok, u_mask), sampler=self.sampler)
        if inputs[0]["source"] is None:  # sampled from noise (augment); a plan's clips are all of one kind
            return generate(self.bundle, texts, None, [t.frames for t in tasks], [t.seed for t in tasks],
                            self.settings.sampler, **common)
        sources = [x["source"][: t.frames] for t, x in zip(tasks, inputs)]
        return transfer(self.bundle, sources, texts, None, self.settings.sampler, **common)

    def _row(self, task: ClipTask, result: GenerationResult, b: int) -> dict[str, Any]:
        joints, features = result.joints[b], result.features[b]
        if not (np.isfinite(joints).all() and np.isfinite(features).all()):
            raise _ClipFailure("sample", "the sampler produced non-finite values")
        ref = result.style_embeddings[b]
        gen = result.generated_style_embeddings[b]
        has_ref = bool(np.isfinite(ref).all())
        try:
            metrics = clip_metrics(joints, FPS)
        except (ValueError, FloatingPointError) as exc:
            raise _ClipFailure("metrics", str(exc)) from None
        similarity = None
        if has_ref:
            similarity = float(np.dot(ref, gen) / max(np.linalg.norm(ref) * np.linalg.norm(gen), 1e-12))
        return {
            "clip_id": task.clip_id, "name": task.name, "job": task.job, "prompt_id": task.prompt_id,
            "prompt": task.prompt, "style_id": task.style_id, "style_label": task.style_label,
            "source_id": task.source_id, "variant": task.variant, "seed": task.seed,
            "length": int(joints.shape[0]), "fps": float(FPS),
            "style_embedding": ref.astype(np.float32) if has_ref else None,
            "generated_style_embedding": gen.astype(np.float32), "joints": joints.astype(np.float32),
            "features": features.astype(np.float32) if self.settings.write_features else None,
            "_features": features,
            "sampler": self.sampler_json, "model_hash": self.model_hash, "style_similarity": similarity,
            **metrics,
        }

    def _run_batch(self, tasks: list[ClipTask], rows: list[dict], errors: list[dict]) -> None:
        ready, inputs = [], []
        for t in tasks:
            try:
                inputs.append(self._inputs(t))
                ready.append(t)
            except _ClipFailure as f:
                errors.append(self._error(t, f.stage, str(f)))
        if not ready:
            return
        try:
            result = self._sample(ready, inputs)
        except (RuntimeError, ValueError, InputError) as exc:
            if len(ready) > 1:
                self.log(f"batch of {len(ready)} failed ({exc}); retrying clip by clip")
                for t in ready:
                    self._run_batch([t], rows, errors)
                return
            errors.append(self._error(ready[0], "sample", f"{type(exc).__name__}: {exc}"))
            return
        built = []
        for b, t in enumerate(ready):
            try:
                built.append((t, self._row(t, result, b)))
            except _ClipFailure as f:
                errors.append(self._error(t, f.stage, str(f)))
        rows.extend(self._scored(built, errors))

    def _scored(self, built: list[tuple[ClipTask, dict]], errors: list[dict]) -> list[dict]:
        """The rows with their scorer columns; a batch the judges fail on is retried clip by clip."""
        out = []
        if self.scorer is not None and built:
            try:
                for (_, row), score in zip(built, self._scores([r for _, r in built])):
                    row.update(score)
            except (RuntimeError, ValueError, InputError) as exc:
                if len(built) > 1:
                    return [r for one in built for r in self._scored([one], errors)]
                errors.append(self._error(built[0][0], "metrics", f"scoring: {type(exc).__name__}: {exc}"))
                return []
        for _, row in built:
            row.pop("_features")
            out.append(row)
        return out

    @staticmethod
    def _error(task: ClipTask, stage: str, reason: str) -> dict[str, Any]:
        return {"clip_id": task.clip_id, "name": task.name, "job": task.job, "prompt_id": task.prompt_id,
                "style_id": task.style_id, "source_id": task.source_id, "variant": task.variant,
                "seed": task.seed, "stage": stage, "error": reason}

    def _write_errors(self, errors: list[dict], k: int) -> None:
        url = errors_url(self.settings.out, k)
        if errors:
            write_table_atomic(build_errors_table(errors), url)
        else:
            remove_file(url)

    # ------------------------------------------------------------------ one shard
    def run_shard(self, k: int) -> dict[str, Any]:
        """Sample every clip of shard ``k`` and write it; returns a summary (rows, errors, seconds, clips/s)."""
        started = time.perf_counter()
        tasks = self.plan.shard_tasks(k)
        rows: list[dict] = []
        errors: list[dict] = []
        bs = max(1, int(self.settings.batch_size))
        for i in range(0, len(tasks), bs):
            self._run_batch(tasks[i:i + bs], rows, errors)
        order = {t.clip_id: t.index for t in tasks}
        rows.sort(key=lambda r: order[r["clip_id"]])
        errors.sort(key=lambda r: order[r["clip_id"]])
        out, table = self.settings.out, build_shard_table(rows)
        if file_exists(shard_url(out, k)):
            # A retried shard (retry_errors): the new clip file replaces the old one first, then its
            # errors are replaced or removed. Killed in between, the stale errors file still names
            # the shard, so the next retry redoes it; no clip is ever only in a deleted file.
            write_table_atomic(table, shard_url(out, k))
            self._write_errors(errors, k)
        else:
            self._write_errors(errors, k)
            # The shard file is written last: its presence is what marks the shard as finished.
            write_table_atomic(table, shard_url(out, k))
        seconds = time.perf_counter() - started
        return {"shard": k, "rows": len(rows), "errors": len(errors), "seconds": round(seconds, 3),
                "frames": int(sum(r["length"] for r in rows)), "device": self.device.type,
                "clips_per_s": round(len(rows) / seconds, 3) if seconds > 0 else None,
                # Peak resident memory of this process so far (Linux reports KiB): per actor in the manifest.
                "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)}


class ShardActor:
    """The Ray Data callable class the jobs run (it needs no Ray itself): one worker per actor, so the
    models load once; each input row is a shard index, each output row that shard's summary."""

    def __init__(self, plan: Plan, settings: WorkerSettings):
        if settings.device != "cpu" and not torch.cuda.is_available():
            # Ray granted a GPU this process cannot use (a driver problem): run, but say so; every shard
            # summary and the manifest record the device that really ran.
            print(f"warning: device {settings.device!r} requested but torch sees no CUDA device here; "
                  "this actor runs on cpu", flush=True)
            settings = dataclasses.replace(settings, device="cpu")
        self.worker = ShardWorker(plan, settings, log=print)

    def __call__(self, batch: dict[str, Any]) -> dict[str, list]:
        out = [self.worker.run_shard(int(k)) for k in batch["shard"]]
        return {key: [o[key] for o in out] for key in out[0]}
