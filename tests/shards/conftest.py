"""Shared helpers of the shard tests (``test_write``, ``test_read``, ``test_check``).

Rows are synthetic (8 frames of random finite joints, 64-d embeddings): no model is needed.
"""
from __future__ import annotations

import json
import uuid

import fsspec
import numpy as np
import pytest

from hyperlora_core.shards.write import (build_errors_table, build_shard_table, errors_url, shard_url,
                                            write_table_atomic)
from schemas import METRIC_COLUMNS

FRAMES = 8
STYLES = ("Chicken", "Zombie")


def make_row(i: int, *, frames: int = FRAMES, style: bool = True, features: bool = True) -> dict:
    """One clip row as the pipeline's worker hands it over: arrays as ndarrays, None where unstylized."""
    rng = np.random.default_rng(i)
    row = {
        "clip_id": i, "name": f"clip_{i:03d}", "job": "augment", "prompt_id": f"p{i % 3}",
        "prompt": f"a person walks {i}", "style_id": f"ref_{i % 2}" if style else None,
        "style_label": STYLES[i % 2] if style else None, "source_id": None, "variant": i % 2, "seed": 1000 + i,
        "length": frames, "fps": 20.0,
        "style_embedding": rng.normal(size=64).astype(np.float32) if style else None,
        "generated_style_embedding": rng.normal(size=64).astype(np.float32),
        "joints": rng.normal(size=(frames, 22, 3)).astype(np.float32),
        "features": rng.normal(size=(frames, 263)).astype(np.float32) if features else None,
        "sampler": {"steps": 50, "w_text": 7.5}, "model_hash": "abc123",
    }
    for m in METRIC_COLUMNS:
        row[m] = float(rng.uniform())
    row["style_similarity"] = float(rng.uniform(-1, 1)) if style else None
    row.update(style_pred_label=STYLES[(i + 1) % 2], style_pred_prob=float(rng.uniform(0.5, 1.0)),
               style_ref_prob=float(rng.uniform(0.0, 0.5)) if style else None,
               text_match_distance=float(rng.uniform(0.0, 2.0)), scorer_hash="def456")
    return row


def make_error(i: int, stage: str = "sample") -> dict:
    return {"clip_id": i, "name": f"clip_{i:03d}", "job": "augment", "prompt_id": "p0", "style_id": "ref_0",
            "source_id": None, "variant": 0, "seed": 1000 + i, "stage": stage, "error": f"boom {i}"}


def write_output(out: str, shards: list[list[int]], errors: dict[int, list[int]] | None = None,
                 planned: int | None = None, n_shards: int | None = None) -> None:
    """A small pipeline output: shard k holds rows ``shards[k]``, errors/k the ids ``errors[k]``, plus plan.json."""
    for k, ids in enumerate(shards):
        write_table_atomic(build_shard_table([make_row(i, style=i % 3 != 0) for i in ids]), shard_url(out, k))
    for k, ids in (errors or {}).items():
        write_table_atomic(build_errors_table([make_error(i) for i in ids]), errors_url(out, k))
    total = sum(map(len, shards)) + sum(map(len, (errors or {}).values()))
    plan = {"planned": total if planned is None else planned, "shards": len(shards) if n_shards is None else n_shards}
    with fsspec.open(f"{out.rstrip('/')}/plan.json", "w") as f:
        json.dump(plan, f)


@pytest.fixture
def mem_url():
    """A fresh ``memory://`` folder, removed afterwards (the memory filesystem is process-wide)."""
    url = f"memory://shards-{uuid.uuid4().hex}"
    yield url
    fs, path = fsspec.core.url_to_fs(url)
    if fs.exists(path):
        fs.rm(path, recursive=True)


@pytest.fixture(params=["local", "memory"])
def out(request, tmp_path, mem_url):
    return str(tmp_path / "run") if request.param == "local" else mem_url
