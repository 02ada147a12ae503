"""Output shards of a pipeline run: names, building, atomic writing, reading back, validation, summary.

An output ``out`` (a local path or any fsspec URL: ``memory://``, ``s3://``, ...) looks like::

    out/shards/shard-000000.parquet   clip rows, schemas.clip_shard (v2)
    out/errors/shard-000000.parquet   the same shard's failed clips, schemas.errors_table (only if any)
    out/plan.json                     {"planned": clips, "shards": shard count, ...}, written first
    out/manifest.json                 schemas.manifest, written last

A shard file appears under its final name only once it is complete (:func:`write_table_atomic`), so
"the file exists" is what marks a shard as finished and lets a rerun skip it. Nothing here imports
Ray: the job's actors call these functions, and so do the CLI and tests.
"""
from __future__ import annotations

import json
import math
import re
import uuid
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas.clip_shard import (CLIP_SHARD_SCHEMA, CLIP_SHARD_VERSION, JOBS, METRIC_COLUMNS,
                                SCHEMA_VERSION_KEY)
from schemas.errors_table import ERROR_STAGES, ERRORS_SCHEMA, ERRORS_VERSION, ERRORS_VERSION_KEY
from schemas.manifest import check_manifest

from ..data.arrays import PROBLEM_DTYPE, PROBLEM_NON_FINITE, PROBLEM_SHAPE, PROBLEM_UNREADABLE, is_safe_id
from ..errors import InputError
from ..motion.skeleton import FEATURE_DIM, NUM_JOINTS

__all__ = [
    "SHARD_DIR", "ERRORS_DIR", "PLAN_FILE", "MANIFEST_FILE",
    "shard_name", "shard_url", "errors_url",
    "build_shard_table", "build_errors_table", "write_table_atomic", "check_writable",
    "finished_shards", "list_shards", "ShardArrays", "read_shard", "read_output",
    "ValidationReport", "validate_output", "summarize_output",
]

SHARD_DIR = "shards"
ERRORS_DIR = "errors"
PLAN_FILE = "plan.json"
MANIFEST_FILE = "manifest.json"

PROBLEM_LENGTH = "length mismatch"
PROBLEM_NULL = "null value"
PROBLEM_MISSING_FIELD = "missing field"

JOINT_VALUES = NUM_JOINTS * 3
_SHARD_RE = re.compile(r"^shard-(\d{6,})\.parquet$")
_TMP_MARK = ".tmp-"
_ARRAY_COLUMNS = ("style_embedding", "generated_style_embedding", "joints", "features")
_EMBEDDINGS = ("style_embedding", "generated_style_embedding")
# Inclusive bounds of the integer columns; -1 is the seed of a transfer row (no noise is drawn).
_INT_RANGES = {"clip_id": (0, 2**63 - 1), "seed": (-1, 2**63 - 1), "variant": (0, 2**31 - 1),
               "length": (1, 2**31 - 1)}
_EXAMPLES = 5  # how many ids / names a problem message lists before "..."


# ---- names ----------------------------------------------------------------------------------------
def shard_name(index: int) -> str:
    """``shard-000123.parquet``: zero-padded so that name order is index order (up to a million shards)."""
    if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)) or index < 0:
        raise InputError("shard index", "bad shard index", expected="an integer >= 0", found=repr(index))
    return f"shard-{int(index):06d}.parquet"


def _join(out: str, *parts: str) -> str:
    # fsspec URLs and local paths both take "/"; os.path.join would break "s3://" on Windows-style rules.
    return "/".join([str(out).rstrip("/")] + list(parts))


def shard_url(out: str, index: int) -> str:
    """Where shard ``index`` of the output ``out`` lives: ``out/shards/shard-<index>.parquet``."""
    return _join(out, SHARD_DIR, shard_name(index))


def errors_url(out: str, index: int) -> str:
    """Where the error rows of shard ``index`` live: ``out/errors/shard-<index>.parquet``."""
    return _join(out, ERRORS_DIR, shard_name(index))


def _filesystem(url: str) -> tuple[fsspec.AbstractFileSystem, str]:
    try:
        fs, path = fsspec.core.url_to_fs(str(url))
    except (ValueError, ImportError) as exc:  # unknown protocol, or its package is not installed
        raise InputError(str(url), "unsupported URL", expected="a local path or an fsspec URL",
                         found=str(exc)) from None
    return fs, path.rstrip("/") or "/"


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
    lo, hi = _INT_RANGES.get(name, (-(2**63), 2**63 - 1))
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
def _split(path: str) -> tuple[str, str]:
    parent, _, name = path.rstrip("/").rpartition("/")
    return parent, name


def write_table_atomic(table: pa.Table, url: str) -> str:
    """Write ``table`` as Parquet to ``url`` so the final name only ever holds a complete file; return ``url``.

    The data goes to a hidden sibling ``.<name>.tmp-<uuid4hex>`` first and is then moved onto the
    final name (a rename on local disks, copy-and-delete on object stores, where the final object
    still appears only once complete). Parent folders are created. A writer killed midway leaves at
    most a temporary file, which :func:`finished_shards` ignores. Failures raise :class:`InputError`
    naming ``url``.
    """
    fs, path = _filesystem(url)
    parent, name = _split(path)
    tmp = f"{parent}/.{name}{_TMP_MARK}{uuid.uuid4().hex}"
    try:
        if parent:
            fs.makedirs(parent, exist_ok=True)
        with fs.open(tmp, "wb") as f:
            pq.write_table(table, f)
        fs.mv(tmp, path)
    except (OSError, pa.ArrowException) as exc:
        try:
            if fs.exists(tmp):
                fs.rm(tmp)
        except OSError:
            pass  # the original error is the one worth reporting; a stray tmp file is ignored by readers
        raise InputError(str(url), "cannot write", expected="a writable location",
                         found=f"{type(exc).__name__}: {exc}") from None
    return str(url)


def check_writable(out: str) -> None:
    """Probe-write and delete a small file under ``out``, so a bad output fails before any work is done."""
    fs, root = _filesystem(out)
    probe = f"{root}/.hyperlora-write-probe-{uuid.uuid4().hex}"
    try:
        fs.makedirs(root, exist_ok=True)
        with fs.open(probe, "wb") as f:
            f.write(b"ok")
        fs.rm(probe)
    except OSError as exc:
        raise InputError(str(out), "output not writable", expected="a folder or URL this process can write",
                         found=f"{type(exc).__name__}: {exc}") from None


# ---- listing ------------------------------------------------------------------------------------------
@dataclass
class _Listing:
    final: dict[int, str]  # shard index -> path on the filesystem
    tmp: list[str]
    other: list[str]


def _scan(out: str, sub: str) -> _Listing:
    fs, root = _filesystem(out)
    folder = f"{root}/{sub}"
    listing = _Listing({}, [], [])
    if not fs.isdir(folder):
        return listing
    for path in sorted(fs.ls(folder, detail=False)):
        name = _split(path)[1]
        match = _SHARD_RE.match(name)
        if match:
            listing.final[int(match.group(1))] = path
        elif _TMP_MARK in name and name.startswith("."):
            listing.tmp.append(name)
        else:
            listing.other.append(name)
    return listing


def finished_shards(out: str) -> set[int]:
    """Indices of the shard files present under ``out/shards/`` (temporary files do not count)."""
    return set(_scan(out, SHARD_DIR).final)


def list_shards(out: str) -> list[str]:
    """URLs (or local paths) of the finished shards of ``out``, in index order."""
    return [shard_url(out, i) for i in sorted(finished_shards(out))]


# ---- reading ------------------------------------------------------------------------------------------
def _read_table(url: str, columns: list[str] | None = None) -> pa.Table:
    fs, path = _filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            return pq.read_table(f, columns=columns)
    except FileNotFoundError:
        raise InputError(str(url), "missing file", expected="a Parquet file") from None
    except (pa.ArrowException, OSError) as exc:
        raise InputError(str(url), PROBLEM_UNREADABLE, expected="a Parquet file", found=str(exc)) from None


def _read_schema(url: str) -> pa.Schema:
    """The Arrow schema (with metadata) from a Parquet footer, without reading any data."""
    fs, path = _filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            return pq.ParquetFile(f).schema_arrow
    except (pa.ArrowException, OSError) as exc:
        raise InputError(str(url), PROBLEM_UNREADABLE, expected="a Parquet file", found=str(exc)) from None


def _type_text(typ: pa.DataType) -> str:
    # Parquet round trips rename a list's item field ("item" / "element"); only the value type matters.
    if pa.types.is_list(typ) or pa.types.is_large_list(typ):
        return f"{'large_' if pa.types.is_large_list(typ) else ''}list<{_type_text(typ.value_type)}>"
    return str(typ)


def _schema_version(schema: pa.Schema, key: bytes) -> int | None:
    raw = (schema.metadata or {}).get(key)
    return int(raw) if raw is not None and raw.isdigit() else None


def _schema_problems(found: pa.Schema, url: str, expected: pa.Schema, key: bytes, current: int) -> list[InputError]:
    """Version metadata present and not newer than ours; every expected column present with its type."""
    problems = []
    raw = (found.metadata or {}).get(key)
    if raw is None or not raw.isdigit():
        problems.append(InputError(url, "missing schema version", field=key.decode(),
                                   expected=f"a version <= {current} in the Parquet metadata",
                                   found="none" if raw is None else repr(raw.decode(errors="replace"))))
    elif int(raw) > current:
        problems.append(InputError(url, "unsupported schema version", field=key.decode(),
                                   expected=f"<= {current}", found=raw.decode()))
    for f in expected:
        index = found.get_field_index(f.name)
        if index < 0:
            why = "duplicate column" if f.name in found.names else "missing column"
            problems.append(InputError(url, why, field=f.name, expected=_type_text(f.type),
                                       found=f"{found.names.count(f.name)} such columns"))
        elif found.field(index).type != f.type:
            problems.append(InputError(url, "wrong column type", field=f.name, expected=_type_text(f.type),
                                       found=_type_text(found.field(index).type)))
    return problems


def _null_problems(table: pa.Table, url: str, schema: pa.Schema) -> list[InputError]:
    problems = []
    for f in schema:
        nulls = table.column(f.name).null_count
        if not f.nullable and nulls:
            problems.append(InputError(url, PROBLEM_NULL, field=f.name, expected="no nulls", found=f"{nulls} nulls"))
    return problems


@dataclass
class _Lists:
    """A list<float32> column as one float32 buffer plus offsets (row i is values[offsets[i]:offsets[i+1]])."""

    values: np.ndarray
    offsets: np.ndarray
    valid: np.ndarray

    @classmethod
    def of(cls, column: pa.ChunkedArray) -> "_Lists":
        arr = column.combine_chunks()
        offsets = arr.offsets.to_numpy().astype(np.int64)
        # One copy of the whole buffer: arrays handed out are then writable and independent of Arrow.
        values = np.array(arr.values.to_numpy(zero_copy_only=False), dtype=np.float32)
        valid = ~np.asarray(arr.is_null().to_numpy(zero_copy_only=False), dtype=bool)
        return cls(values, offsets, valid)

    @property
    def sizes(self) -> np.ndarray:
        return np.diff(self.offsets)

    def row(self, i: int) -> np.ndarray:
        return self.values[self.offsets[i]:self.offsets[i + 1]]

    def non_finite_rows(self) -> np.ndarray:
        bad = np.flatnonzero(~np.isfinite(self.values))
        rows = np.searchsorted(self.offsets, bad, side="right") - 1
        rows = np.unique(rows[(rows >= 0) & (rows < len(self.valid))])
        return rows[self.valid[rows]]

    def matrix(self) -> tuple[np.ndarray, list[int]]:
        """(N, S) float32 with NaN rows for null or empty entries; also the distinct non-empty sizes."""
        sizes = self.sizes
        present = self.valid & (sizes > 0)
        widths = sorted({int(s) for s in sizes[present]})
        width = widths[0] if len(widths) == 1 else 0
        out = np.full((len(sizes), width), np.nan, dtype=np.float32)
        if width:
            rows = np.flatnonzero(present)
            out[rows] = self.values[self.offsets[rows, None] + np.arange(width)]
        return out, widths


def _rows_problem(url: str, rows: np.ndarray, names: list[str], problem: str, column: str, expected: str,
                  found_first: str) -> InputError:
    first = int(rows[0])
    more = f" (and {len(rows) - 1} more rows)" if len(rows) > 1 else ""
    return InputError(f"{url}, row {first}", problem, field=f"{column} of {names[first]!r}", expected=expected,
                      found=found_first + more)


def _clip_row_problems(table: pa.Table, url: str) -> list[InputError]:
    """Per-row checks of a clip shard whose schema is right and required columns hold no nulls."""
    problems: list[InputError] = []
    names = table.column("name").to_pylist()
    lengths = table.column("length").to_numpy().astype(np.int64)
    short = np.flatnonzero(lengths < 1)
    if short.size:
        problems.append(_rows_problem(url, short, names, "too few frames", "length", "at least 1 frame",
                                      str(lengths[short[0]])))
    for column, per in (("joints", JOINT_VALUES), ("features", FEATURE_DIM)):
        lists = _Lists.of(table.column(column))
        wrong = np.flatnonzero(lists.valid & (lists.sizes != lengths * per))
        if wrong.size:
            r = wrong[0]
            problems.append(_rows_problem(url, wrong, names, PROBLEM_LENGTH, column,
                                          f"length*{per} = {lengths[r] * per} values", f"{lists.sizes[r]}"))
        bad = lists.non_finite_rows()
        if bad.size:
            problems.append(_rows_problem(url, bad, names, PROBLEM_NON_FINITE, column, "finite numbers",
                                          "NaN or inf values"))
    for column in _EMBEDDINGS:
        _, widths = _Lists.of(table.column(column)).matrix()
        if len(widths) > 1:
            problems.append(InputError(url, "inconsistent embedding sizes", field=column, expected="one size",
                                       found=", ".join(map(str, widths))))
    jobs = set(table.column("job").unique().to_pylist())
    if not jobs <= set(JOBS):
        problems.append(InputError(url, "unknown value", field="job", expected=" | ".join(JOBS),
                                   found=", ".join(sorted(map(repr, jobs - set(JOBS))))))
    unsafe = [i for i, n in enumerate(names) if not is_safe_id(n)]
    if unsafe:
        problems.append(_rows_problem(url, np.array(unsafe), names, "unsafe name", "name",
                                      "a file-safe name of [A-Za-z0-9._-]", repr(names[unsafe[0]])))
    return problems


def _shard_problems(table: pa.Table, url: str) -> list[InputError]:
    problems = _schema_problems(table.schema, url, CLIP_SHARD_SCHEMA, SCHEMA_VERSION_KEY, CLIP_SHARD_VERSION)
    if any(p.field != SCHEMA_VERSION_KEY.decode() for p in problems):
        return problems  # row checks need every column with its type; a version problem alone does not stop them
    nulls = _null_problems(table, url, CLIP_SHARD_SCHEMA)
    if nulls:
        return problems + nulls
    return problems + _clip_row_problems(table, url)


@dataclass
class ShardArrays:
    """The rows of one or more shards as numpy arrays and lists, in row order.

    Scalars are arrays (``clip_id`` int64, ``variants`` int32, ``seeds`` int64, ``lengths`` int32,
    ``fps`` float32); strings are lists (None where null). ``joints[i]`` is float32 ``(T_i, 22, 3)``,
    ``features[i]`` float32 ``(T_i, 263)`` or None. Embeddings are ``(N, S)`` float32 with NaN rows
    where the shard holds null (or an empty list). ``metrics`` maps each metric column to a float32
    array, NaN for null. ``sampler`` holds the parsed sampler settings of every row.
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
        return cls(**out)


_LIST_FIELDS = ("names", "jobs", "prompt_ids", "prompts", "style_ids", "style_labels", "source_ids", "joints",
                "features", "sampler", "model_hash")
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
        metrics={m: np.empty(0, np.float32) for m in METRIC_COLUMNS}, sampler=[], model_hash=[])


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
    )


def read_shard(url: str) -> ShardArrays:
    """Read one v2 clip shard into :class:`ShardArrays`; the first problem found raises :class:`InputError`.

    The checks are those of :func:`validate_output` for one file (readable, version, columns and
    types, no nulls in required columns, array sizes matching ``length``, finite arrays).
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


# ---- validation ---------------------------------------------------------------------------------------
@dataclass
class ValidationReport:
    """What :func:`validate_output` found: counts, ``problems`` (each an :class:`InputError`) and ``notes``
    (remarks that do not make the output bad, such as temporary files left by an interrupted writer)."""

    out: str
    shards: int = 0
    rows: int = 0
    error_shards: int = 0
    error_rows: int = 0
    planned: int | None = None
    planned_shards: int | None = None
    problems: list[InputError] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self, limit: int | None = None) -> str:
        """A few lines for a terminal: the counts, then the problems (the first ``limit``) and notes."""
        plan = "" if self.planned is None else f" of {self.planned} planned in {self.planned_shards} shards"
        head = (f"{self.out}: {self.shards} shards, {self.rows} rows, {self.error_rows} error rows "
                f"({self.error_shards} error files){plan}: ")
        head += "ok" if self.ok else f"{len(self.problems)} problems"
        shown = self.problems if limit is None else self.problems[:limit]
        lines = [head] + [f"  problem: {p}" for p in shown]
        if len(shown) < len(self.problems):
            lines.append(f"  ... and {len(self.problems) - len(shown)} more problems")
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])


def _read_json(out: str, name: str) -> tuple[str, Any]:
    """(url, parsed JSON) of ``out/name``; (url, None) when absent; InputError when unreadable."""
    url = _join(out, name)
    fs, path = _filesystem(url)
    if not fs.isfile(path):
        return url, None
    try:
        with fs.open(path, "rb") as f:
            return url, json.loads(f.read().decode("utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(url, PROBLEM_UNREADABLE, expected="a JSON file", found=str(exc)) from None


def _plan(out: str) -> tuple[str, int, int] | None:
    url, plan = _read_json(out, PLAN_FILE)
    if plan is None:
        return None
    if not isinstance(plan, dict):
        raise InputError(url, "bad plan", expected="a JSON object", found=type(plan).__name__)
    for key in ("planned", "shards"):
        value = plan.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(url, "bad plan", field=key, expected="an integer >= 0", found=repr(value))
    return url, plan["planned"], plan["shards"]


def _names(indices: Iterable[int]) -> str:
    items = sorted(indices)
    text = ", ".join(shard_name(i) for i in items[:_EXAMPLES])
    return text + (f", ... ({len(items)} in all)" if len(items) > _EXAMPLES else "")


def _check_ids(ids: np.ndarray, url: str, seen: dict[int, str], report: ValidationReport) -> None:
    unique, counts = np.unique(ids, return_counts=True)
    within = unique[counts > 1]
    if within.size:
        report.problems.append(InputError(url, "duplicate clip_id", field="clip_id", expected="unique ids",
                                          found=f"{within.size} ids repeated in this file, first {int(within[0])}"))
    across = [int(i) for i in unique if int(i) in seen]
    if across:
        report.problems.append(InputError(url, "duplicate clip_id", field="clip_id",
                                          expected="ids unique across shards and error tables",
                                          found=f"{len(across)} ids also in {seen[across[0]]}, first {across[0]}"))
    for i in unique:
        seen.setdefault(int(i), url)


def _validate_files(out: str, sub: str, report: ValidationReport, seen: dict[int, str]) -> set[int]:
    listing = _scan(out, sub)
    if listing.tmp:
        report.notes.append(f"{_join(out, sub)}: {len(listing.tmp)} temporary files of interrupted writes "
                            f"(ignored), e.g. {listing.tmp[0]}")
    if listing.other:
        report.notes.append(f"{_join(out, sub)}: {len(listing.other)} files that are not shards (ignored), "
                            f"e.g. {listing.other[0]}")
    clips = sub == SHARD_DIR
    for index in sorted(listing.final):
        url = (shard_url if clips else errors_url)(out, index)
        try:
            table = _read_table(url)
        except InputError as err:
            report.problems.append(err)
            continue
        if clips:
            problems = _shard_problems(table, url)
        else:
            problems = _schema_problems(table.schema, url, ERRORS_SCHEMA, ERRORS_VERSION_KEY, ERRORS_VERSION)
            if not problems:
                problems = _null_problems(table, url, ERRORS_SCHEMA)
                stages = set(table.column("stage").unique().to_pylist()) - set(ERROR_STAGES) - {None}
                if stages:
                    problems.append(InputError(url, "unknown value", field="stage", expected=" | ".join(ERROR_STAGES),
                                               found=", ".join(sorted(map(repr, stages)))))
        report.problems.extend(problems)
        if clips:
            report.rows += table.num_rows
        else:
            report.error_rows += table.num_rows
        if "clip_id" in table.column_names and pa.types.is_integer(table.schema.field("clip_id").type):
            ids = table.column("clip_id").drop_null().to_numpy()
            _check_ids(np.asarray(ids, dtype=np.int64), url, seen, report)
    return set(listing.final)


def validate_output(out: str) -> ValidationReport:
    """Check a pipeline output (see the module docstring) without trusting anything in it.

    Per shard: readable Parquet, schema version present and not newer than this code's, every
    column present with its type, no nulls in required columns, ``joints``/``features`` sizes equal
    ``length`` times 66/263, finite arrays; ``clip_id`` unique within and across shards and error
    tables; error tables checked against their schema. With ``plan.json``: written plus error rows
    equal ``planned``, no shard index at or beyond ``shards``, and each missing shard reported. A
    ``manifest.json`` must pass :func:`schemas.manifest.check_manifest`.
    """
    report = ValidationReport(out=str(out))
    fs, root = _filesystem(out)
    if not fs.isdir(root):
        report.problems.append(InputError(str(out), "missing output", expected="a pipeline output folder",
                                          found="nothing" if not fs.exists(root) else "a file"))
        return report
    seen: dict[int, str] = {}
    shards = _validate_files(out, SHARD_DIR, report, seen)
    errors = _validate_files(out, ERRORS_DIR, report, seen)
    report.shards, report.error_shards = len(shards), len(errors)
    try:
        plan = _plan(out)
    except InputError as err:
        report.problems.append(err)
        plan = None
    if plan is not None:
        url, planned, n_shards = plan
        report.planned, report.planned_shards = planned, n_shards
        missing = set(range(n_shards)) - shards
        if missing:
            report.problems.append(InputError(_join(out, SHARD_DIR), "missing shards",
                                              expected=f"{n_shards} shards ({PLAN_FILE})",
                                              found=f"{len(missing)} missing: {_names(missing)}"))
        for sub, indices in ((SHARD_DIR, shards), (ERRORS_DIR, errors)):
            extra = {i for i in indices if i >= n_shards}
            if extra:
                report.problems.append(InputError(_join(out, sub), "shards outside the plan",
                                                  expected=f"indices below {n_shards} ({PLAN_FILE})",
                                                  found=_names(extra)))
        if report.rows + report.error_rows != planned:
            report.problems.append(InputError(url, "count mismatch", field="planned",
                                              expected=f"{planned} planned clips = rows + error rows",
                                              found=f"{report.rows} rows + {report.error_rows} error rows = "
                                                    f"{report.rows + report.error_rows}"))
    elif not shards:
        report.problems.append(InputError(_join(out, SHARD_DIR), "no shards", expected="shard-*.parquet files",
                                          found="none (and no plan.json)"))
    try:
        url, manifest = _read_json(out, MANIFEST_FILE)
        if manifest is not None:
            check_manifest(manifest, url)
    except InputError as err:
        report.problems.append(err)
    return report


# ---- summary --------------------------------------------------------------------------------------------
def _stats(values: np.ndarray) -> dict[str, float | int | None]:
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    if not x.size:
        return {"count": 0, "mean": None, "std": None, "min": None, "median": None, "p95": None, "max": None}
    return {"count": int(x.size), "mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()),
            "median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def summarize_output(out: str, examples: int = _EXAMPLES) -> dict[str, Any]:
    """Counts and statistics of a pipeline output, for ``hyperlora inspect`` and reports.

    Keys: ``out``, ``shards``, ``error_shards``, ``rows``, ``error_rows``, ``errors_by_stage``,
    ``error_examples`` (the first ``examples`` "stage: name: error" lines), ``schema_versions``,
    ``columns`` (name -> type of the first readable shard), ``jobs`` and ``styles`` (row counts;
    unstylized rows under ``"(none)"``), ``metrics`` (per metric: count, mean, std, min, median, p95,
    max, NaN ignored), ``frames`` (mean, min, max), ``unreadable`` (files that could not be read),
    ``plan`` and ``manifest`` (the JSON documents, or None). Only the small columns are read.
    """
    wanted = ["job", "style_label", "length", *METRIC_COLUMNS]
    summary: dict[str, Any] = {"out": str(out), "shards": 0, "error_shards": 0, "rows": 0, "error_rows": 0,
                               "errors_by_stage": {}, "error_examples": [], "schema_versions": [], "columns": {},
                               "jobs": {}, "styles": {}, "metrics": {}, "frames": {}, "unreadable": [],
                               "plan": None, "manifest": None}
    versions: set[int | None] = set()
    jobs: Counter[str] = Counter()
    styles: Counter[str] = Counter()
    lengths: list[np.ndarray] = []
    metrics: dict[str, list[np.ndarray]] = {m: [] for m in METRIC_COLUMNS}
    for url in list_shards(out):
        try:
            schema = _read_schema(url)
            table = _read_table(url, columns=[c for c in wanted if c in schema.names])
        except InputError:
            summary["unreadable"].append(url)
            continue
        summary["shards"] += 1
        summary["rows"] += table.num_rows
        versions.add(_schema_version(schema, SCHEMA_VERSION_KEY))
        if not summary["columns"]:
            summary["columns"] = {f.name: _type_text(f.type) for f in schema}
        if "job" in table.column_names:
            jobs.update(table.column("job").to_pylist())
        if "style_label" in table.column_names:
            styles.update("(none)" if s is None else s for s in table.column("style_label").to_pylist())
        if "length" in table.column_names:
            lengths.append(np.asarray(table.column("length").to_numpy(), dtype=np.float64))
        for m in METRIC_COLUMNS:
            if m in table.column_names:
                metrics[m].append(np.asarray(table.column(m).to_numpy(), dtype=np.float64))
    stages: Counter[str] = Counter()
    for index in sorted(_scan(out, ERRORS_DIR).final):
        url = errors_url(out, index)
        try:
            table = _read_table(url)
        except InputError:
            summary["unreadable"].append(url)
            continue
        summary["error_shards"] += 1
        summary["error_rows"] += table.num_rows
        if {"stage", "name", "error"} <= set(table.column_names):
            for stage, name, error in zip(*(table.column(c).to_pylist() for c in ("stage", "name", "error"))):
                stages[str(stage)] += 1
                if len(summary["error_examples"]) < examples:
                    summary["error_examples"].append(f"{stage}: {name}: {error}")
    summary["errors_by_stage"] = dict(stages.most_common())
    summary["schema_versions"] = sorted(v for v in versions if v is not None) + (["none"] if None in versions else [])
    summary["jobs"] = dict(jobs.most_common())
    summary["styles"] = dict(styles.most_common())
    summary["metrics"] = {m: _stats(np.concatenate(v) if v else np.empty(0)) for m, v in metrics.items()}
    frames = _stats(np.concatenate(lengths) if lengths else np.empty(0))
    summary["frames"] = {"mean": frames["mean"], "min": frames["min"], "max": frames["max"]}
    for key, name in (("plan", PLAN_FILE), ("manifest", MANIFEST_FILE)):
        try:
            summary[key] = _read_json(out, name)[1]
        except InputError as err:
            summary[key] = None
            summary[f"{key}_error"] = str(err)
    return summary
