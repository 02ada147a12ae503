"""Output shards of a pipeline run, the read side: a shard or a whole output back as numpy arrays.

:func:`read_shard` checks one clip shard (the per-file checks of :func:`.check.validate_output`)
and returns its rows as :class:`ShardArrays`; :func:`read_output` concatenates every finished shard
of an output in index order. The layout of an output is described in :mod:`.shards`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pyarrow as pa

from schemas.clip_shard import METRIC_COLUMNS, SCORE_COLUMNS

from ..errors import InputError
from ..motion.skeleton import FEATURE_DIM, NUM_JOINTS
from .table import _EMBEDDINGS, _Lists, _read_table, _shard_problems
from .write import list_shards

__all__ = ["ShardArrays", "read_shard", "read_output", "read_columns"]


def read_columns(url: str, columns: list[str]) -> dict[str, list]:
    """Some columns of one shard as Python lists, without reading the motion (InputError when unreadable)."""
    table = _read_table(url, columns)
    return {c: table.column(c).to_pylist() for c in columns}


@dataclass
class ShardArrays:
    """The rows of one or more shards as numpy arrays and lists, in row order.

    Scalars are arrays (``clip_id`` int64, ``variants`` int32, ``seeds`` int64, ``lengths`` int32,
    ``fps`` float32); strings are lists (None where null). ``joints[i]`` is float32 ``(T_i, 22, 3)``,
    ``features[i]`` float32 ``(T_i, 263)`` or None. Embeddings are ``(N, S)`` float32 with NaN rows
    where the shard holds null (or an empty list). ``metrics`` maps each metric column to a float32
    array, NaN for null. ``sampler`` holds the parsed sampler settings of every row. ``scores`` maps
    each float scorer column (``style_pred_prob``, ``style_ref_prob``, ``text_match_distance``) to a
    float32 array and ``style_pred_labels`` / ``scorer_hash`` are lists; NaN / None for rows of v2
    shards, which have no scorer columns.
    """

    clip_id: np.ndarray
    names: list[str]
    jobs: list[str]
    prompt_ids: list[str]
    prompts: list[str]
    style_ids: list[str | None]
    style_labels: list[str | None]
    source_ids: list[str | None]
    variants: np.ndarray
    seeds: np.ndarray
    lengths: np.ndarray
    fps: np.ndarray
    joints: list[np.ndarray]
    features: list[np.ndarray | None]
    style_embedding: np.ndarray
    generated_style_embedding: np.ndarray
    metrics: dict[str, np.ndarray]
    sampler: list[dict[str, Any]]
    model_hash: list[str]
    style_pred_labels: list[str | None]
    scores: dict[str, np.ndarray]
    scorer_hash: list[str | None]

    def __len__(self) -> int:
        return int(self.clip_id.shape[0])

    @classmethod
    def concat(cls, parts: Sequence["ShardArrays"], sources: Sequence[str] | None = None) -> "ShardArrays":
        """Rows of ``parts`` one after the other; embeddings of width 0 (all null) widen to NaN rows."""
        sources = list(sources) if sources is not None else [f"part {i}" for i in range(len(parts))]
        if not parts:
            return _empty_arrays()
        out: dict[str, Any] = {}
        for name in _LIST_FIELDS:
            out[name] = [x for p in parts for x in getattr(p, name)]
        for name in _ARRAY_FIELDS:
            out[name] = np.concatenate([getattr(p, name) for p in parts])
        for name in _EMBEDDINGS:
            out[name] = _stack_embeddings([getattr(p, name) for p in parts], sources, name)
        out["metrics"] = {m: np.concatenate([p.metrics[m] for p in parts]) for m in METRIC_COLUMNS}
        out["scores"] = {m: np.concatenate([p.scores[m] for p in parts]) for m in SCORE_COLUMNS}
        return cls(**out)


_LIST_FIELDS = ("names", "jobs", "prompt_ids", "prompts", "style_ids", "style_labels", "source_ids", "joints",
                "features", "sampler", "model_hash", "style_pred_labels", "scorer_hash")
_ARRAY_FIELDS = ("clip_id", "variants", "seeds", "lengths", "fps")


def _stack_embeddings(mats: list[np.ndarray], sources: list[str], name: str) -> np.ndarray:
    sized = [(s, m.shape[1]) for s, m in zip(sources, mats) if m.shape[1] and len(m)]
    width = sized[0][1] if sized else 0
    odd = next(((s, w) for s, w in sized if w != width), None)
    if odd is not None:
        raise InputError(odd[0], "inconsistent embedding sizes", field=name,
                         expected=f"{width} values like {sized[0][0]}", found=f"{odd[1]}")
    return np.concatenate([m if m.shape[1] == width else np.full((len(m), width), np.nan, np.float32)
                           for m in mats]) if mats else np.empty((0, 0), np.float32)


def _empty_arrays() -> ShardArrays:
    return ShardArrays(
        clip_id=np.empty(0, np.int64), names=[], jobs=[], prompt_ids=[], prompts=[], style_ids=[], style_labels=[],
        source_ids=[], variants=np.empty(0, np.int32), seeds=np.empty(0, np.int64), lengths=np.empty(0, np.int32),
        fps=np.empty(0, np.float32), joints=[], features=[], style_embedding=np.empty((0, 0), np.float32),
        generated_style_embedding=np.empty((0, 0), np.float32),
        metrics={m: np.empty(0, np.float32) for m in METRIC_COLUMNS}, sampler=[], model_hash=[],
        style_pred_labels=[], scores={m: np.empty(0, np.float32) for m in SCORE_COLUMNS}, scorer_hash=[])


def _floats(column: pa.ChunkedArray) -> np.ndarray:
    return np.asarray(column.to_numpy(), dtype=np.float32)  # nulls come out as NaN


def _parse_sampler(text: str, where: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise InputError(where, "bad JSON", field="sampler", expected="a JSON object", found=str(exc)) from None
    if not isinstance(value, dict):
        raise InputError(where, "bad JSON", field="sampler", expected="a JSON object", found=type(value).__name__)
    return value


def _strings_or_none(table: pa.Table, name: str) -> list[str | None]:
    return table.column(name).to_pylist() if name in table.column_names else [None] * table.num_rows


def _floats_or_nan(table: pa.Table, name: str) -> np.ndarray:
    return _floats(table.column(name)) if name in table.column_names else np.full(table.num_rows, np.nan, np.float32)


def _arrays(table: pa.Table, url: str) -> ShardArrays:
    lengths = table.column("length").to_numpy().astype(np.int32)
    joints = _Lists.of(table.column("joints"))
    features = _Lists.of(table.column("features"))
    embeddings = {name: _Lists.of(table.column(name)).matrix()[0] for name in _EMBEDDINGS}
    return ShardArrays(
        clip_id=table.column("clip_id").to_numpy().astype(np.int64),
        names=table.column("name").to_pylist(),
        jobs=table.column("job").to_pylist(),
        prompt_ids=table.column("prompt_id").to_pylist(),
        prompts=table.column("prompt").to_pylist(),
        style_ids=table.column("style_id").to_pylist(),
        style_labels=table.column("style_label").to_pylist(),
        source_ids=table.column("source_id").to_pylist(),
        variants=table.column("variant").to_numpy().astype(np.int32),
        seeds=table.column("seed").to_numpy().astype(np.int64),
        lengths=lengths,
        fps=_floats(table.column("fps")),
        joints=[joints.row(i).reshape(int(t), NUM_JOINTS, 3) for i, t in enumerate(lengths)],
        features=[features.row(i).reshape(int(t), FEATURE_DIM) if features.valid[i] else None
                  for i, t in enumerate(lengths)],
        style_embedding=embeddings["style_embedding"],
        generated_style_embedding=embeddings["generated_style_embedding"],
        metrics={m: _floats(table.column(m)) for m in METRIC_COLUMNS},
        sampler=[_parse_sampler(s, f"{url}, row {i}") for i, s in enumerate(table.column("sampler").to_pylist())],
        model_hash=table.column("model_hash").to_pylist(),
        style_pred_labels=_strings_or_none(table, "style_pred_label"),
        scores={m: _floats_or_nan(table, m) for m in SCORE_COLUMNS},
        scorer_hash=_strings_or_none(table, "scorer_hash"),
    )


def read_shard(url: str) -> ShardArrays:
    """Read one v2 or v3 clip shard into :class:`ShardArrays`; the first problem found raises :class:`InputError`.

    The checks are those of :func:`.check.validate_output` for one file (readable, version,
    columns and types, no nulls in required columns, array sizes matching ``length``, finite arrays).
    """
    table = _read_table(url)
    problems = _shard_problems(table, str(url))
    if problems:
        raise problems[0]
    return _arrays(table, str(url))


def read_output(out: str) -> ShardArrays:
    """Every finished shard of ``out`` read with :func:`read_shard` and concatenated in shard-index order."""
    urls = list_shards(out)
    return ShardArrays.concat([read_shard(u) for u in urls], urls)
