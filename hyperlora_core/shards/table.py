"""Private helpers shared by :mod:`.write`, :mod:`.read` and :mod:`.check`.

URL joining and filesystem lookup, the listing of an output's ``shards/`` and ``errors/`` folders,
and the per-file checks of a clip shard (schema version and columns, nulls, array sizes, finite
values) that both reading a shard and validating an output apply. Not part of the public API.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas.clip_shard import CLIP_SHARD_VERSION, JOBS, SCHEMA_VERSION_KEY, schema_for_version

from ..arrays import PROBLEM_NON_FINITE, PROBLEM_UNREADABLE, is_safe_id
from ..errors import InputError
from ..fileio import filesystem, is_temporary
from ..motion.skeleton import FEATURE_DIM, NUM_JOINTS

PROBLEM_LENGTH = "length mismatch"
PROBLEM_NULL = "null value"

JOINT_VALUES = NUM_JOINTS * 3
_SHARD_RE = re.compile(r"^shard-(\d{6,})\.parquet$")
_EMBEDDINGS = ("style_embedding", "generated_style_embedding")


# ---- paths ----------------------------------------------------------------------------------------
def _join(out: str, *parts: str) -> str:
    # fsspec URLs and local paths both take "/"; os.path.join would break "s3://" on Windows-style rules.
    return "/".join([str(out).rstrip("/")] + list(parts))


_filesystem = filesystem


def _split(path: str) -> tuple[str, str]:
    parent, _, name = path.rstrip("/").rpartition("/")
    return parent, name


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
        elif is_temporary(name):
            listing.tmp.append(name)
        else:
            listing.other.append(name)
    return listing


# ---- reading ------------------------------------------------------------------------------------------
def _read_table(url: str, columns: list[str] | None = None) -> pa.Table:
    fs, path = _filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            return pq.read_table(f, columns=columns, page_checksum_verification=True)
    except FileNotFoundError:
        raise InputError(str(url), "missing file", expected="a Parquet file") from None
    except (pa.ArrowException, OSError) as exc:
        raise InputError(str(url), PROBLEM_UNREADABLE, expected="a Parquet file", found=str(exc)) from None


def _type_text(typ: pa.DataType) -> str:
    # Parquet round trips rename a list's item field ("item" / "element"); only the value type matters.
    if pa.types.is_list(typ) or pa.types.is_large_list(typ):
        return f"{'large_' if pa.types.is_large_list(typ) else ''}list<{_type_text(typ.value_type)}>"
    return str(typ)


# ---- checks of one clip shard ---------------------------------------------------------------------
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


def shard_version(schema: pa.Schema) -> int | None:
    """The schema version written in a shard's metadata (None when absent or not a number)."""
    raw = (schema.metadata or {}).get(SCHEMA_VERSION_KEY)
    return int(raw) if raw is not None and raw.isdigit() else None


def _shard_problems(table: pa.Table, url: str) -> list[InputError]:
    expected = schema_for_version(shard_version(table.schema))  # a v2 shard lacks only the scorer columns
    problems = _schema_problems(table.schema, url, expected, SCHEMA_VERSION_KEY, CLIP_SHARD_VERSION)
    if any(p.field != SCHEMA_VERSION_KEY.decode() for p in problems):
        return problems  # row checks need every column with its type; a version problem alone does not stop them
    nulls = _null_problems(table, url, expected)
    if nulls:
        return problems + nulls
    return problems + _clip_row_problems(table, url)
