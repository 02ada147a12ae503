"""Output shards of a pipeline run, the write side: names and URLs, validated tables, atomic writing, listing.

An output ``out`` (a local path or any fsspec URL: ``memory://``, ``s3://``, ...) looks like::

    out/shards/shard-000000.parquet   clip rows, schemas.clip_shard (v3)
    out/errors/shard-000000.parquet   the same shard's failed clips, schemas.errors_table (only if any)
    out/plan.json                     {"planned": clips, "shards": shard count, ...}, written first
    out/manifest.json                 schemas.manifest, written last

A shard file appears under its final name only once it is complete (:func:`write_table_atomic`), so
"the file exists" is what marks a shard as finished and lets a rerun skip it. Reading shards back is
:mod:`.read`; validating and summarising a whole output is :mod:`.check`. Nothing here
imports Ray: the job's actors call these functions, and so do the CLI and tests.
"""
from __future__ import annotations

import json
import math
import uuid
from typing import Any, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas.clip_shard import CLIP_SHARD_SCHEMA, JOBS
from schemas.errors_table import ERROR_STAGES, ERRORS_SCHEMA

from ..arrays import PROBLEM_DTYPE, PROBLEM_NON_FINITE, PROBLEM_SHAPE, is_safe_id
from ..errors import InputError
from ..fileio import atomic_write
from ..motion.skeleton import FEATURE_DIM, NUM_JOINTS
from .table import _EMBEDDINGS, PROBLEM_LENGTH, PROBLEM_NULL, _filesystem, _join, _scan

__all__ = [
    "SHARD_DIR", "ERRORS_DIR", "PLAN_FILE", "MANIFEST_FILE",
    "shard_name", "shard_url", "errors_url",
    "build_shard_table", "build_errors_table", "write_table_atomic", "check_writable",
    "finished_shards", "errored_shards", "list_shards", "remove_file", "file_exists", "parquet_rows",
]

SHARD_DIR = "shards"
ERRORS_DIR = "errors"
PLAN_FILE = "plan.json"
MANIFEST_FILE = "manifest.json"

PROBLEM_MISSING_FIELD = "missing field"

_ARRAY_COLUMNS = ("style_embedding", "generated_style_embedding", "joints", "features")
# Inclusive bounds of the integer columns; -1 is the seed of a transfer row (no noise is drawn).
_INT_RANGES = {"clip_id": (0, 2**63 - 1), "seed": (-1, 2**63 - 1), "variant": (0, 2**31 - 1),
               "length": (1, 2**31 - 1)}
# Probabilities may exceed 1 by float32 rounding of a window mean; more than that is a bug upstream.
_SCORE_RANGES = {"style_pred_prob": (0.0, 1.0 + 1e-5), "style_ref_prob": (0.0, 1.0 + 1e-5),
                 "text_match_distance": (0.0, math.inf)}


# ---- names ----------------------------------------------------------------------------------------
def shard_name(index: int) -> str:
    """``shard-000123.parquet``: zero-padded so that name order is index order (up to a million shards)."""
    if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)) or index < 0:
        raise InputError("shard index", "bad shard index", expected="an integer >= 0", found=repr(index))
    return f"shard-{int(index):06d}.parquet"


def shard_url(out: str, index: int) -> str:
    """Where shard ``index`` of the output ``out`` lives: ``out/shards/shard-<index>.parquet``."""
    return _join(out, SHARD_DIR, shard_name(index))


def errors_url(out: str, index: int) -> str:
    """Where the error rows of shard ``index`` live: ``out/errors/shard-<index>.parquet``."""
    return _join(out, ERRORS_DIR, shard_name(index))


# ---- building tables --------------------------------------------------------------------------------
def _describe(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:60] + '...' if len(text) > 60 else text}"


def _where(row: Any, i: int) -> str:
    name = row.get("name") if isinstance(row, Mapping) else None
    return f"row {i} (clip {name!r})" if isinstance(name, str) else f"row {i}"


def _integer(value: Any, where: str, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(where, "wrong type", field=name, expected="an integer", found=_describe(value))
    lo, hi = _INT_RANGES[name]  # a new integer column must say its range here
    if not lo <= int(value) <= hi:
        raise InputError(where, "out of range", field=name, expected=f"{lo} to {hi}", found=str(value))
    return int(value)


def _real(value: Any, where: str, name: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(where, "wrong type", field=name, expected="a number", found=_describe(value))
    return float(value)


def _scalar(row: Mapping[str, Any], f: pa.Field, where: str) -> Any:
    """The row's value for a scalar column, checked against the column's type and nullability."""
    if f.name not in row and not f.nullable:
        raise InputError(where, PROBLEM_MISSING_FIELD, field=f.name, expected=f"a {f.type} value", found="no key")
    value = row.get(f.name)
    if value is None:
        if f.nullable:
            return None
        raise InputError(where, PROBLEM_NULL, field=f.name, expected=f"a {f.type} value", found="None")
    if pa.types.is_integer(f.type):
        return _integer(value, where, f.name)
    if pa.types.is_floating(f.type):
        return _real(value, where, f.name)
    if not isinstance(value, str):
        raise InputError(where, "wrong type", field=f.name, expected="a string", found=_describe(value))
    return value


def _float_array(value: Any, where: str, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except ValueError as exc:  # ragged nested lists
        raise InputError(where, PROBLEM_SHAPE, field=name, expected="a numeric array", found=str(exc)) from None
    if arr.dtype.kind not in "fiu":
        raise InputError(where, PROBLEM_DTYPE, field=name, expected="real numbers", found=str(arr.dtype))
    # float64 beyond float32's range turns into inf here and is caught by the finiteness check.
    with np.errstate(over="ignore"):
        return np.ascontiguousarray(arr, dtype=np.float32)


def _check_finite(arr: np.ndarray, where: str, name: str, per_frame: int | None) -> None:
    bad = ~np.isfinite(arr.reshape(-1))
    if not bad.any():
        return
    n_nan = int(np.isnan(arr).sum())
    first = int(np.argmax(bad))
    at = f"first in frame {first // per_frame}" if per_frame else f"first at index {first}"
    raise InputError(where, PROBLEM_NON_FINITE, field=name, expected="finite numbers",
                     found=f"{n_nan} NaN and {int(bad.sum()) - n_nan} inf values, {at}")


def _frames(value: Any, where: str, name: str, length: int, frame_shape: tuple[int, ...]) -> np.ndarray:
    """A per-frame array given as ``(length, *frame_shape)`` or flat; returned flat float32."""
    arr = _float_array(value, where, name)
    per = int(np.prod(frame_shape))
    if arr.ndim == 1:
        if arr.size != length * per:
            raise InputError(where, PROBLEM_LENGTH, field=name, expected=f"length*{per} = {length * per} values",
                             found=f"{arr.size}")
    elif arr.shape != (length,) + frame_shape:
        raise InputError(where, PROBLEM_SHAPE, field=name,
                         expected=f"{(length,) + frame_shape} (length {length}) or flat", found=str(arr.shape))
    _check_finite(arr, where, name, per)
    return arr.reshape(-1)


def _vector(value: Any, where: str, name: str) -> np.ndarray:
    arr = _float_array(value, where, name)
    if arr.ndim != 1:
        raise InputError(where, PROBLEM_SHAPE, field=name, expected="a 1-D vector", found=str(arr.shape))
    _check_finite(arr, where, name, None)
    return arr


def _sampler_json(value: Any, where: str) -> str:
    # A dict is serialised here so every writer produces the same text for the same settings.
    if isinstance(value, Mapping):
        try:
            return json.dumps(dict(value), sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise InputError(where, "wrong type", field="sampler", expected="JSON-serialisable settings",
                             found=str(exc)) from None
    if not isinstance(value, str):
        raise InputError(where, PROBLEM_MISSING_FIELD if value is None else "wrong type", field="sampler",
                         expected="a JSON object (string or dict)", found=_describe(value))
    try:
        parsed = json.loads(value)
    except ValueError as exc:
        raise InputError(where, "bad JSON", field="sampler", expected="a JSON object", found=str(exc)) from None
    if not isinstance(parsed, dict):
        raise InputError(where, "bad JSON", field="sampler", expected="a JSON object", found=type(parsed).__name__)
    return value


def _check_keys(row: Any, schema: pa.Schema, where: str) -> None:
    if not isinstance(row, Mapping):
        raise InputError(where, "wrong type", expected="a dict of column values", found=type(row).__name__)
    unknown = sorted(set(row) - set(schema.names))
    if unknown:
        # A typo in a column name would otherwise silently write a null or fail far from its cause.
        raise InputError(where, "unknown field", field=", ".join(map(str, unknown)),
                         expected="only the schema's columns", found=f"{len(unknown)} other keys")


def _check_choice(value: str, where: str, name: str, choices: Sequence[str]) -> None:
    if value not in choices:
        raise InputError(where, "unknown value", field=name, expected=" | ".join(choices), found=repr(value))


def _check_name(value: str, where: str) -> None:
    if not is_safe_id(value):
        raise InputError(where, "unsafe name", field="name", expected="a file-safe name of [A-Za-z0-9._-]",
                         found=repr(value))


def _clip_row(row: Mapping[str, Any], where: str) -> dict[str, Any]:
    _check_keys(row, CLIP_SHARD_SCHEMA, where)
    clean: dict[str, Any] = {}
    for f in CLIP_SHARD_SCHEMA:
        if f.name not in _ARRAY_COLUMNS and f.name != "sampler":
            clean[f.name] = _scalar(row, f, where)
    _check_name(clean["name"], where)
    _check_choice(clean["job"], where, "job", JOBS)
    if not (math.isfinite(clean["fps"]) and clean["fps"] > 0):
        raise InputError(where, "out of range", field="fps", expected="a positive frame rate", found=str(clean["fps"]))
    for name, (lo, hi) in _SCORE_RANGES.items():
        v = clean[name]
        if v is not None and not (math.isfinite(v) and lo <= v <= hi):
            raise InputError(where, "out of range", field=name, expected=f"{lo} to {hi}", found=str(v))
    clean["sampler"] = _sampler_json(row.get("sampler"), where)
    length = clean["length"]
    if row.get("joints") is None:
        raise InputError(where, PROBLEM_MISSING_FIELD if "joints" not in row else PROBLEM_NULL, field="joints",
                         expected=f"({length}, {NUM_JOINTS}, 3) joints", found="nothing")
    clean["joints"] = _frames(row["joints"], where, "joints", length, (NUM_JOINTS, 3))
    features = row.get("features")
    clean["features"] = None if features is None else _frames(features, where, "features", length, (FEATURE_DIM,))
    reference = row.get("style_embedding")
    clean["style_embedding"] = None if reference is None else _vector(reference, where, "style_embedding")
    if row.get("generated_style_embedding") is None:
        raise InputError(where, PROBLEM_MISSING_FIELD, field="generated_style_embedding",
                         expected="a 1-D vector (may be empty)", found="nothing")
    clean["generated_style_embedding"] = _vector(row["generated_style_embedding"], where, "generated_style_embedding")
    return clean


def _check_widths(clean: list[dict[str, Any]], wheres: list[str]) -> None:
    """Every non-empty embedding of one column has the same size, so readers can stack them (N, S)."""
    for name in _EMBEDDINGS:
        first: tuple[int, str] | None = None
        for row, where in zip(clean, wheres):
            vec = row[name]
            if vec is None or vec.size == 0:
                continue
            if first is None:
                first = (vec.size, where)
            elif vec.size != first[0]:
                raise InputError(where, "inconsistent embedding sizes", field=name,
                                 expected=f"{first[0]} values like {first[1]}", found=f"{vec.size}")


def _list_array(values: list[np.ndarray | None]) -> pa.Array:
    """A list<float32> column built from one concatenated buffer (no per-element Python conversion)."""
    sizes = np.array([0 if v is None else v.size for v in values], dtype=np.int64)
    offsets = np.zeros(len(values) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    if offsets[-1] >= 2**31:
        raise InputError("shard", "shard too large", expected="fewer than 2**31 values per list column",
                         found=f"{int(offsets[-1])}; write smaller shards")
    present = [v for v in values if v is not None]
    flat = np.concatenate(present) if present else np.empty(0, np.float32)
    mask = pa.array([v is None for v in values], type=pa.bool_()) if len(present) < len(values) else None
    return pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32)), pa.array(flat, type=pa.float32()),
                                    mask=mask)


def _to_table(columns: dict[str, list[Any]], schema: pa.Schema) -> pa.Table:
    arrays = [_list_array(columns[f.name]) if pa.types.is_list(f.type) else pa.array(columns[f.name], type=f.type)
              for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def build_shard_table(rows: Sequence[Mapping[str, Any]]) -> pa.Table:
    """One clip shard (:data:`schemas.CLIP_SHARD_SCHEMA`, with its version metadata) from row dicts.

    Each row has the schema's column names (nullable ones may be left out). ``joints`` may be
    ``(length, 22, 3)`` or flat, ``features`` ``(length, 263)``, flat or None, embeddings 1-D or None
    (``generated_style_embedding`` may be empty), ``sampler`` a JSON string or a dict. Arrays must be
    finite and are stored as float32. Any violation raises an :class:`InputError` naming the row's
    index and clip name and the field. An empty ``rows`` gives an empty table (a shard whose clips all
    failed is still written, so that it counts as finished).
    """
    wheres = [_where(row, i) for i, row in enumerate(rows)]
    clean = [_clip_row(row, where) for row, where in zip(rows, wheres)]
    _check_widths(clean, wheres)
    return _to_table({name: [row[name] for row in clean] for name in CLIP_SHARD_SCHEMA.names}, CLIP_SHARD_SCHEMA)


def build_errors_table(rows: Sequence[Mapping[str, Any]]) -> pa.Table:
    """One error table (:data:`schemas.ERRORS_SCHEMA`) from row dicts, validated like :func:`build_shard_table`."""
    columns: dict[str, list[Any]] = {name: [] for name in ERRORS_SCHEMA.names}
    for i, row in enumerate(rows):
        where = _where(row, i)
        _check_keys(row, ERRORS_SCHEMA, where)
        clean = {f.name: _scalar(row, f, where) for f in ERRORS_SCHEMA}
        _check_name(clean["name"], where)
        _check_choice(clean["job"], where, "job", JOBS)
        _check_choice(clean["stage"], where, "stage", ERROR_STAGES)
        for name, value in clean.items():
            columns[name].append(value)
    return _to_table(columns, ERRORS_SCHEMA)


# ---- writing ------------------------------------------------------------------------------------------
def write_table_atomic(table: pa.Table, url: str) -> str:
    """Write ``table`` as Parquet to ``url`` through :func:`~hyperlora_core.fileio.atomic_write` (the final
    name only ever holds a complete file; :func:`finished_shards` skips the temporary ones); return ``url``."""
    # Page CRCs (Parquet's own, readable by any reader): a flipped byte fails our reads instead of
    # turning into finite garbage that validates.
    return atomic_write(url, lambda f: pq.write_table(table, f, write_page_checksum=True))


def check_writable(out: str) -> None:
    """Probe-write and delete a small file under ``out``, so a bad output fails before any work is done.

    Folders the probe had to create are removed again: a job refused later (bad weights, bad styles)
    leaves no empty output behind; the first real write creates them for good.
    """
    fs, root = _filesystem(out)
    missing = []  # folders the probe will create, deepest first
    folder = root
    while folder and folder != "/" and not fs.exists(folder):
        missing.append(folder)
        folder = folder.rpartition("/")[0]
    probe = f"{root}/.hyperlora-write-probe-{uuid.uuid4().hex}"
    try:
        fs.makedirs(root, exist_ok=True)
        with fs.open(probe, "wb") as f:
            f.write(b"ok")
        fs.rm(probe)
    except OSError as exc:
        raise InputError(str(out), "output not writable", expected="a folder or URL this process can write",
                         found=f"{type(exc).__name__}: {exc}") from None
    finally:
        _remove_empty_folders(fs, missing)


def _remove_empty_folders(fs: Any, folders: list[str]) -> None:
    """Remove ``folders`` (deepest first) while they exist and are empty."""
    for made in folders:
        try:
            if fs.exists(made) and not fs.ls(made, detail=False):
                fs.rmdir(made)
        except OSError:
            return  # someone else wrote there meanwhile: leave it and the folders above it


# ---- listing ------------------------------------------------------------------------------------------
def finished_shards(out: str) -> set[int]:
    """Indices of the shard files present under ``out/shards/`` (temporary files do not count)."""
    return set(_scan(out, SHARD_DIR).final)


def errored_shards(out: str) -> set[int]:
    """Indices of the shards with an errors file under ``out/errors/`` (some of their clips failed)."""
    return set(_scan(out, ERRORS_DIR).final)


def parquet_rows(url: str) -> int | None:
    """Rows of the Parquet file at ``url`` from its footer; None when it is missing or not a readable Parquet
    file (truncated, overwritten): what a resume checks before it trusts a finished shard."""
    fs, path = _filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            return int(pq.ParquetFile(f).metadata.num_rows)
    except (OSError, pa.ArrowException, ValueError):
        return None


def file_exists(url: str) -> bool:
    fs, path = _filesystem(url)
    return bool(fs.exists(path))


def remove_file(url: str) -> None:
    """Delete ``url`` if it exists (a stale errors file after a successful retry)."""
    fs, path = _filesystem(url)
    try:
        if fs.exists(path):
            fs.rm(path)
    except OSError as exc:
        raise InputError(str(url), "cannot delete", expected="a writable location",
                         found=f"{type(exc).__name__}: {exc}") from None


def list_shards(out: str) -> list[str]:
    """URLs (or local paths) of the finished shards of ``out``, in index order."""
    return [shard_url(out, i) for i in sorted(finished_shards(out))]
