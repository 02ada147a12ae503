"""One self-contained HTML page about a pipeline output (``hyperlora report OUT``).

The page holds the run's counts, its ``manifest.json`` as tables, a grid of animated stick-figure
previews per style (GIFs inlined as ``data:`` URIs), histograms of the per-clip metric and scorer
columns (inline SVG), per-style scorer figures and the rows of the error tables. It loads nothing
from anywhere: a browser opens it from a file, offline. A few lines of inline JS add a style filter.

Shards are read one at a time with :func:`~hyperlora_core.shards.read.read_shard` (every check of a
read applies); only the small columns of every row and the joints of the previewed clips are kept,
so a large run does not have to fit in memory.
"""
from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from html import escape
from typing import Any

import numpy as np

from schemas.clip_shard import METRIC_COLUMNS, SCORE_COLUMNS

from ..progress import Progress
from ..errors import InputError
from ..fileio import read_json, write_text
from ..shards.check import check_manifest
from ..shards.read import ShardArrays, read_columns, read_shard
from ..shards.write import (MANIFEST_FILE, PLAN_FILE, SHARD_DIR, errored_shards, errors_url, list_shards,
                            shard_name)
from .charts import fmt_num as _num
from .charts import histogram_svg
from .charts import html_table as _table
from .charts import kv_table as _kv
from .render import gif_bytes

__all__ = ["REPORT_FILE", "NO_STYLE", "build_report", "write_report"]

REPORT_FILE = "report.html"
NO_STYLE = "(none)"  # the group of unstylized rows, as ``hyperlora inspect`` names it
_ERROR_COLUMNS = ("clip_id", "name", "stage", "prompt_id", "style_id", "variant", "error")
_MAX_ERROR_ROWS = 200
_TOP_KEYS = ("job", "model_hash", "scorer_hash", "code_version", "clips_per_s", "clips_per_actor_s")


@dataclass
class _Preview:
    name: str
    prompt_id: str
    prompt: str
    length: int
    variant: int
    pred: str | None
    pred_prob: float
    joints: np.ndarray


@dataclass
class _Style:
    rows: int = 0
    prompts: set[str] = field(default_factory=set)
    scores: dict[str, list[float]] = field(default_factory=lambda: {m: [] for m in SCORE_COLUMNS})
    judged: int = 0  # rows whose reference label the classifier knows
    agreed: int = 0  # ... and whose top-1 is that label
    chosen: list[_Preview] = field(default_factory=list)  # distinct prompts first
    spare: list[_Preview] = field(default_factory=list)


@dataclass
class _Run:
    rows: int = 0
    shards: int = 0
    prompts: set[str] = field(default_factory=set)
    columns: dict[str, list[np.ndarray]] = field(
        default_factory=lambda: {m: [] for m in (*METRIC_COLUMNS, *SCORE_COLUMNS)})
    styles: dict[str, _Style] = field(default_factory=dict)


def _add_shard(run: _Run, arr: ShardArrays, per_style: int) -> None:
    run.shards += 1
    run.rows += len(arr)
    run.prompts.update(arr.prompt_ids)
    for m in METRIC_COLUMNS:
        run.columns[m].append(arr.metrics[m])
    for m in SCORE_COLUMNS:
        run.columns[m].append(arr.scores[m])
    for i in range(len(arr)):
        label = arr.style_labels[i]
        st = run.styles.setdefault(NO_STYLE if label is None else label, _Style())
        st.rows += 1
        st.prompts.add(arr.prompt_ids[i])
        for m in SCORE_COLUMNS:
            st.scores[m].append(float(arr.scores[m][i]))
        pred = arr.style_pred_labels[i]
        if label is not None and pred is not None and np.isfinite(arr.scores["style_ref_prob"][i]):
            st.judged += 1
            st.agreed += pred == label
        fresh = arr.prompt_ids[i] not in {c.prompt_id for c in st.chosen}
        take = len(st.chosen) < per_style and fresh
        if take or len(st.spare) < per_style:
            # A copy: a view would keep the whole shard's joint buffer alive.
            preview = _Preview(arr.names[i], arr.prompt_ids[i], arr.prompts[i], int(arr.lengths[i]),
                               int(arr.variants[i]), pred, float(arr.scores["style_pred_prob"][i]),
                               np.array(arr.joints[i]))
            (st.chosen if take else st.spare).append(preview)


def _read_errors(out: str) -> tuple[int, list[dict[str, Any]], list[str]]:
    """(error rows in all, the first rows with their shard name, problems reading error files)."""
    total, rows, problems = 0, [], []
    for index in sorted(errored_shards(out)):
        try:
            cols = read_columns(errors_url(out, index), list(_ERROR_COLUMNS))
        except InputError as err:
            problems.append(str(err))
            continue
        n = len(cols["clip_id"])
        total += n
        rows += [{"shard": shard_name(index), **{c: cols[c][j] for c in _ERROR_COLUMNS}}
                 for j in range(min(n, _MAX_ERROR_ROWS - len(rows)))]
    return total, rows, problems


def _read_doc(out: str, name: str) -> tuple[Any, str | None]:
    """(parsed JSON or None, the problem with it or None): a bad manifest is shown, not fatal."""
    url = f"{str(out).rstrip('/')}/{name}"
    try:
        doc = read_json(url)
    except InputError as err:
        return None, str(err)
    try:
        if name == MANIFEST_FILE and doc is not None:
            check_manifest(doc, url)
    except InputError as err:
        return doc, str(err)
    return doc, None


# ---- formatting ------------------------------------------------------------------------------------
def _value(value: Any) -> str:
    if isinstance(value, list):
        if len(value) <= 8 and all(not isinstance(v, (dict, list)) for v in value):
            return ", ".join(_num(v) for v in value) or "[]"
        text = json.dumps(value, default=str)
        return f"{len(value)} entries: {text[:300]}{'…' if len(text) > 300 else ''}"
    return "null" if value is None else _num(value)


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    rows = []
    for k, v in d.items():
        if isinstance(v, dict) and v:
            rows += _flatten(v, f"{prefix}{k}.")
        else:
            rows.append((f"{prefix}{k}", _value(v)))
    return rows


def _mean(values: list[float] | np.ndarray) -> float | None:
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


# ---- sections --------------------------------------------------------------------------------------
def _counts_html(run: _Run, n_errors: int, plan: Any) -> str:
    styles = sum(1 for s in run.styles if s != NO_STYLE)
    cards = [(run.rows, "clips"), (styles, "styles"), (len(run.prompts), "prompts"), (n_errors, "errors"),
             (run.shards, "shards")]
    if isinstance(plan, dict) and "planned" in plan:
        cards.append((plan["planned"], "planned"))
    return "".join(f'<div class="card" id="count-{escape(what)}"><b>{escape(_num(n))}</b><span>{escape(what)}'
                   f"</span></div>" for n, what in cards)


def _manifest_html(manifest: Any, problem: str | None) -> str:
    head = f'<p class="problem">{escape(problem)}</p>' if problem is not None else ""
    if not isinstance(manifest, dict):
        return head or f'<p class="note">no {MANIFEST_FILE}: the run has not finished (it is written last).</p>'
    top = [(k, _value(manifest[k])) for k in _TOP_KEYS if k in manifest]
    top += [(k, _value(v)) for k, v in manifest.items() if k not in _TOP_KEYS and not isinstance(v, dict)]
    parts = [head, _kv(top, "kv manifest-top")]
    for k, v in manifest.items():
        if isinstance(v, dict):
            rows = _flatten(v) or [("(empty)", "")]
            parts.append(f'<details><summary>{escape(k)}</summary>{_kv(rows)}</details>')  # long: folded
    return "".join(parts)


def _stats_row(name: str, values: np.ndarray) -> list[str]:
    x = values[np.isfinite(values)].astype(np.float64)
    if not x.size:
        return [name, "0"] + ["—"] * 5
    return [name, str(x.size)] + [_num(float(f(x))) for f in (np.mean, np.median, lambda a: np.percentile(a, 95),
                                                                    np.min, np.max)]


def _charts_html(run: _Run, names: tuple[str, ...]) -> str:
    values = {m: np.concatenate(run.columns[m]) if run.columns[m] else np.empty(0) for m in names}
    charts = "".join(histogram_svg(values[m], m) for m in names)
    stats = _table(["column", "count", "mean", "median", "p95", "min", "max"],
                   [_stats_row(m, values[m]) for m in names], "stats")
    return f'<div class="charts">{charts}</div>{stats}'


def _scorers_html(run: _Run, styles: list[str]) -> str:
    rows = []
    for label in styles:
        st = run.styles[label]
        share = f"{100 * st.agreed / st.judged:.1f}% of {st.judged}" if st.judged else "—"
        rows.append([label, str(st.rows)] + [_num(_mean(st.scores[m])) for m in SCORE_COLUMNS] + [share])
    head = ["style", "clips", *(f"mean {m}" for m in SCORE_COLUMNS), "predicted = reference style"]
    return _table(head, rows, "scorers", "scorer-row") + _charts_html(run, SCORE_COLUMNS)


def _preview_html(p: _Preview, size: int, step: int) -> str:
    data = base64.b64encode(gif_bytes(p.joints, size=size, step=step)).decode("ascii")
    prompt = p.prompt if len(p.prompt) <= 90 else p.prompt[:87] + "…"
    pred = f"<br>predicted {escape(p.pred)} ({_num(p.pred_prob)})" if p.pred is not None else ""
    return (f'<figure class="clip"><img src="data:image/gif;base64,{data}" width="{size}" height="{size}" '
            f'alt="{escape(p.name)}" title="{escape(p.prompt)}"><figcaption><b>{escape(p.name)}</b><br>'
            f"{escape(prompt)}<br>{p.length} frames · variant {p.variant}{pred}</figcaption></figure>")


def _previews_html(run: _Run, styles: list[str], per_style: int, size: int, step: int) -> str:
    parts = ['<div class="filter"><label>Style <select id="style-filter"><option value="">all styles</option>'
             '</select></label> <span id="shown"></span></div>']
    for k, label in enumerate(styles):
        st = run.styles[label]
        shown = (st.chosen + st.spare)[:per_style]
        figures = "".join(_preview_html(p, size, step) for p in shown) or '<p class="note">no previews</p>'
        parts.append(f'<section class="style" id="style-{k}" data-style="{escape(label)}"><h3>{escape(label)} '
                     f"<small>{st.rows} clips · {len(st.prompts)} prompts · showing {len(shown)}</small></h3>"
                     f'<div class="grid">{figures}</div></section>')
    return "".join(parts)


def _errors_html(total: int, rows: list[dict[str, Any]], problems: list[str]) -> str:
    parts = [f'<p class="problem">{escape(p)}</p>' for p in problems]
    if not total:
        return "".join(parts) + '<p class="note">no error rows.</p>'
    head = ["shard", *_ERROR_COLUMNS]
    parts.append(_table(head, [[_value(r[c]) for c in head] for r in rows], "errors", "error-row"))
    if total > len(rows):
        parts.append(f'<p class="note">… and {total - len(rows)} more error rows (hyperlora inspect OUT).</p>')
    return "".join(parts)


_CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:0 auto;max-width:1240px;padding:16px;color:#222;background:#fafafa}
h1{margin:0 0 4px}h2{border-bottom:2px solid #3465a4;padding-bottom:2px;margin-top:28px}
h3 small{color:#666;font-weight:normal}
.out{color:#555;word-break:break-all}.cards{display:flex;gap:12px;flex-wrap:wrap}
.card{background:#fff;border:1px solid #ddd;border-radius:6px;padding:10px 18px;min-width:90px;text-align:center}
.card b{display:block;font-size:26px;color:#3465a4}.card span{color:#555}
table{border-collapse:collapse;background:#fff;margin:8px 0}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}td{word-break:break-word}
thead th{background:#eef2f8}table.kv th{background:#f4f4f4;font-weight:normal;white-space:nowrap}
details{margin:6px 0}summary{cursor:pointer;font-weight:bold}.charts{display:flex;flex-wrap:wrap;gap:10px}
.hist{background:#fff;border:1px solid #ddd}.grid{display:flex;flex-wrap:wrap;gap:12px}
figure.clip{margin:0;width:180px;background:#fff;border:1px solid #ddd;border-radius:6px;padding:8px;font-size:12px}
figure.clip img{display:block;margin:0 auto 4px;border:1px solid #eee}.problem{color:#a40000}.note{color:#666}
table.errors td:last-child{font-family:monospace;font-size:12px}.filter{margin:8px 0}
"""

_JS = """
(function () {
  "use strict";
  var select = document.getElementById("style-filter");
  var shown = document.getElementById("shown");
  var sections = Array.prototype.slice.call(document.querySelectorAll("section.style"));
  if (!select || !shown) { return; }
  sections.forEach(function (s) {
    var option = document.createElement("option");
    option.value = s.getAttribute("data-style");
    option.textContent = option.value;
    select.appendChild(option);
  });
  function apply() {
    var n = 0;
    sections.forEach(function (s) {
      var on = !select.value || s.getAttribute("data-style") === select.value;
      s.hidden = !on;
      if (on) { n += s.querySelectorAll("img").length; }
    });
    shown.textContent = n + " previews shown";
  }
  select.addEventListener("change", apply);
  apply();
  document.body.setAttribute("data-ready", "1");
})();
"""


def build_report(out: str, *, per_style: int = 4, size: int = 160, step: int = 2) -> str:
    """The report page of the pipeline output ``out`` as HTML text.

    ``per_style`` previews per style (distinct prompts first), each a ``size`` px GIF of every ``step``-th
    frame. Raises :class:`InputError` when ``out`` has no shards or a shard does not pass its read checks.
    """
    urls = list_shards(out)
    if not urls:
        raise InputError(f"{str(out).rstrip('/')}/{SHARD_DIR}", "no shards",
                         expected="shard-*.parquet files of a pipeline output", found="none")
    run = _Run()
    with Progress(len(urls), "report", "shards") as progress:
        for url in urls:
            _add_shard(run, read_shard(url), per_style)
            progress.update(1)
    n_errors, error_rows, error_problems = _read_errors(out)
    manifest, manifest_problem = _read_doc(out, MANIFEST_FILE)
    plan, _ = _read_doc(out, PLAN_FILE)
    styles = sorted(s for s in run.styles if s != NO_STYLE) + ([NO_STYLE] if NO_STYLE in run.styles else [])
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = [
        f"<header><h1>hyperlora run report</h1><p class=\"out\">{escape(str(out))} · written {when}</p></header>",
        f'<section id="counts"><h2>Counts</h2><div class="cards">{_counts_html(run, n_errors, plan)}</div></section>',
        # What a person came to see first: the clips, then how they score; the run's record last.
        f'<section id="previews"><h2>Previews by style</h2>{_previews_html(run, styles, per_style, size, step)}'
        "</section>",
        f'<section id="scorers"><h2>Scorers</h2>{_scorers_html(run, styles)}</section>',
        f'<section id="metrics"><h2>Metrics</h2>{_charts_html(run, METRIC_COLUMNS)}</section>',
        f'<section id="errors"><h2>Errors</h2>{_errors_html(n_errors, error_rows, error_problems)}</section>',
        f'<section id="manifest"><h2>Manifest</h2>{_manifest_html(manifest, manifest_problem)}</section>',
    ]
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>hyperlora report: {escape(str(out))}</title><style>{_CSS}</style></head>\n<body>"
            + "\n".join(body) + f"\n<script>{_JS}</script>\n</body></html>\n")


def write_report(out: str, html: str | None = None, **options: Any) -> str:
    """Write :func:`build_report` of ``out`` atomically to ``html`` (default ``out/report.html``; an output
    on a URL needs an explicit ``html``); returns where it went."""
    if html is None:
        if "://" in str(out):
            raise InputError(str(out), "no report path", field="--html",
                             expected="a file to write for an output on a URL", found="none")
        html = f"{str(out).rstrip('/')}/{REPORT_FILE}"
    return write_text(html, build_report(out, **options))
