"""HTML pieces of the run report (:mod:`.report`): number formatting, tables and inline SVG charts.

Text only, no plotting library. A chart is an ``<svg>`` element as a string to paste into the page as
is (inline SVG needs no ``xmlns``, so the page names no URL at all): sizes in pixels, text escaped,
NaN values left out.
"""
from __future__ import annotations

from html import escape
from typing import Any

import numpy as np

_BAR = "#3465a4"
_AXIS = "#888888"
_TEXT = "#333333"


def _fmt(value: float) -> str:
    return f"{value:.3g}"


def fmt_num(value: Any) -> str:
    """A number for a table cell: ints whole, floats to 4 significant digits, None / NaN as a dash."""
    if value is None or isinstance(value, float) and not np.isfinite(value):
        return "—"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4g}"
    return str(value)


def html_table(head: list[str], rows: list[list[str]], cls: str = "", row_cls: str = "") -> str:
    """A table with a header row; every cell is escaped here."""
    th = "".join(f"<th>{escape(h)}</th>" for h in head)
    body = "".join(f'<tr class="{row_cls}">' + "".join(f"<td>{escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>'


def kv_table(rows: list[tuple[str, str]], cls: str = "kv") -> str:
    """A two-column table of (key, value) text, escaped."""
    body = "".join(f"<tr><th>{escape(k)}</th><td>{escape(v)}</td></tr>" for k, v in rows)
    return f'<table class="{cls}"><tbody>{body}</tbody></table>'


def histogram_svg(values: np.ndarray, title: str, *, bins: int = 20, width: int = 320, height: int = 170) -> str:
    """A histogram of the finite ``values`` with ``bins`` bars, min/max ticks and the count in the title."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    left, right, top, bottom = 36, 10, 22, 30
    plot_w, plot_h = width - left - right, height - top - bottom
    parts = [f'<svg class="hist" width="{width}" height="{height}" '
             f'viewBox="0 0 {width} {height}" role="img" aria-label="{escape(title)} histogram">',
             f'<text x="{left}" y="14" font-size="12" fill="{_TEXT}">{escape(title)} (n={x.size})</text>']
    if not x.size:
        parts.append(f'<text x="{width / 2:.0f}" y="{top + plot_h / 2:.0f}" font-size="12" fill="{_AXIS}" '
                     f'text-anchor="middle">no values</text></svg>')
        return "".join(parts)
    lo, hi = float(x.min()), float(x.max())
    if hi <= lo:  # one value: a single bar centred on it
        lo, hi = lo - 0.5, hi + 0.5
    counts, edges = np.histogram(x, bins=bins, range=(lo, hi))
    peak = max(int(counts.max()), 1)
    bar_w = plot_w / bins
    for k, c in enumerate(counts):
        if not c:
            continue
        h = plot_h * c / peak
        parts.append(f'<rect x="{left + k * bar_w:.1f}" y="{top + plot_h - h:.1f}" width="{max(bar_w - 1, 1):.1f}" '
                     f'height="{h:.1f}" fill="{_BAR}"><title>{_fmt(edges[k])} to {_fmt(edges[k + 1])}: {c}'
                     f'</title></rect>')
    base = top + plot_h
    parts += [f'<line x1="{left}" y1="{base}" x2="{left + plot_w}" y2="{base}" stroke="{_AXIS}"/>',
              f'<line x1="{left}" y1="{top}" x2="{left}" y2="{base}" stroke="{_AXIS}"/>',
              f'<text x="{left - 4}" y="{top + 4}" font-size="10" fill="{_TEXT}" text-anchor="end">{peak}</text>',
              f'<text x="{left - 4}" y="{base}" font-size="10" fill="{_TEXT}" text-anchor="end">0</text>',
              f'<text x="{left}" y="{base + 14}" font-size="10" fill="{_TEXT}">{_fmt(lo)}</text>',
              f'<text x="{left + plot_w}" y="{base + 14}" font-size="10" fill="{_TEXT}" '
              f'text-anchor="end">{_fmt(hi)}</text>',
              "</svg>"]
    return "".join(parts)
