"""Checks and summaries of a whole pipeline output (the layout described in :mod:`.shards`).

:func:`validate_output` checks every shard and error table, the plan and the manifest without
trusting anything in them and returns a :class:`ValidationReport` (``hyperlora validate``);
:func:`summarize_output` gives counts and metric statistics (``hyperlora inspect``).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas.clip_shard import METRIC_COLUMNS, SCHEMA_VERSION_KEY, SCORE_COLUMNS
from schemas.errors_table import ERROR_STAGES, ERRORS_SCHEMA, ERRORS_VERSION, ERRORS_VERSION_KEY
from schemas.manifest import manifest_problem

from ..arrays import PROBLEM_UNREADABLE
from ..errors import InputError
from ..fileio import read_json
from .table import (_filesystem, _join, _null_problems, _read_table, _scan, _schema_problems, _shard_problems,
                            _type_text)
from .write import ERRORS_DIR, MANIFEST_FILE, PLAN_FILE, SHARD_DIR, errors_url, list_shards, shard_name, shard_url

__all__ = ["ValidationReport", "validate_output", "summarize_output", "check_manifest"]


def check_manifest(d: Any, source: str) -> None:
    """Raise :class:`InputError` naming ``source`` and the key when a required key is absent or mistyped
    (the layout is ``schemas.manifest``)."""
    problem = manifest_problem(d)
    if problem is not None:
        raise InputError(source, problem["problem"], field=problem["field"], expected=problem["expected"],
                         found=problem["found"])

_EXAMPLES = 5  # how many ids / names a problem message lists before "..."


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
    return url, read_json(url)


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
    """Check a pipeline output (see :mod:`.shards`) without trusting anything in it.

    Per shard: readable Parquet, schema version present and not newer than this code's, every
    column present with its type, no nulls in required columns, ``joints``/``features`` sizes equal
    ``length`` times 66/263, finite arrays; ``clip_id`` unique within and across shards and error
    tables; error tables checked against their schema. With ``plan.json``: written plus error rows
    equal ``planned``, no shard index at or beyond ``shards``, and each missing shard reported. A
    ``manifest.json`` must pass :func:`check_manifest`.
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
def _read_schema(url: str) -> pa.Schema:
    """The Arrow schema (with metadata) from a Parquet footer, without reading any data."""
    fs, path = _filesystem(url)
    try:
        with fs.open(path, "rb") as f:
            return pq.ParquetFile(f).schema_arrow
    except (pa.ArrowException, OSError) as exc:
        raise InputError(str(url), PROBLEM_UNREADABLE, expected="a Parquet file", found=str(exc)) from None


def _schema_version(schema: pa.Schema, key: bytes) -> int | None:
    raw = (schema.metadata or {}).get(key)
    return int(raw) if raw is not None and raw.isdigit() else None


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
    max, NaN ignored; the scorer columns of v3 shards too), ``style_recognition`` (rows whose reference
    label is one the classifier knows, and the fraction where its top-1 is that label: the run's SRA
    top-1), ``frames`` (mean, min, max), ``unreadable`` (files that could not be read), ``plan`` and
    ``manifest`` (the JSON documents, or None). Only the small columns are read.
    """
    numeric = (*METRIC_COLUMNS, *SCORE_COLUMNS)
    wanted = ["job", "style_label", "length", "style_pred_label", *numeric]
    summary: dict[str, Any] = {"out": str(out), "shards": 0, "error_shards": 0, "rows": 0, "error_rows": 0,
                               "errors_by_stage": {}, "error_examples": [], "schema_versions": [], "columns": {},
                               "jobs": {}, "styles": {}, "metrics": {}, "frames": {}, "unreadable": [],
                               "plan": None, "manifest": None}
    versions: set[int | None] = set()
    jobs: Counter[str] = Counter()
    styles: Counter[str] = Counter()
    lengths: list[np.ndarray] = []
    metrics: dict[str, list[np.ndarray]] = {m: [] for m in numeric}
    judged = agreed = 0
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
        for m in numeric:
            if m in table.column_names:
                metrics[m].append(np.asarray(table.column(m).to_numpy(), dtype=np.float64))
        if {"style_label", "style_pred_label", "style_ref_prob"} <= set(table.column_names):
            # style_ref_prob is null where the classifier does not know the reference's label
            pairs = [(a, b) for a, b, p in zip(*(table.column(c).to_pylist()
                                                  for c in ("style_label", "style_pred_label", "style_ref_prob")))
                     if a is not None and b is not None and p is not None]
            judged += len(pairs)
            agreed += sum(a == b for a, b in pairs)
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
    summary["metrics"] = {m: _stats(np.concatenate(v) if v else np.empty(0)) for m, v in metrics.items()
                          if m in METRIC_COLUMNS or v}
    summary["style_recognition"] = {"rows": judged, "top1": agreed / judged if judged else None}
    frames = _stats(np.concatenate(lengths) if lengths else np.empty(0))
    summary["frames"] = {"mean": frames["mean"], "min": frames["min"], "max": frames["max"]}
    for key, name in (("plan", PLAN_FILE), ("manifest", MANIFEST_FILE)):
        try:
            summary[key] = _read_json(out, name)[1]
        except InputError as err:
            summary[key] = None
            summary[f"{key}_error"] = str(err)
    return summary
