"""Interleaved timing and the JSON lines every benchmark prints (docs/performance.md)."""
from __future__ import annotations

import json
import sys
import time
from typing import Callable

import numpy as np


def interleaved(variants: dict[str, Callable[[], object]], reps: int = 5, warmup: int = 1) -> dict[str, list[float]]:
    """Wall seconds of each variant, run in turn within every repetition (A B C, A B C, ...)."""
    for _ in range(warmup):
        for fn in variants.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(reps):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def spread(values) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "p25": float(np.percentile(v, 25)), "p75": float(np.percentile(v, 75))}


def paired_ratio(num: list[float], den: list[float], num_scale: float = 1.0, den_scale: float = 1.0) -> dict[str, float]:
    """Median and spread of (num[i] / num_scale) / (den[i] / den_scale) over repetitions i."""
    r = [(a / num_scale) / (b / den_scale) for a, b in zip(num, den)]
    return {k: round(v, 4) for k, v in spread(r).items()}


def emit(figure: str, out=None, **fields) -> dict:
    """Print one figure as a JSON line and return it."""
    row = {"figure": figure, **fields}
    print(json.dumps(row, sort_keys=False, default=_plain), file=out or sys.stdout, flush=True)
    return row


def _plain(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return str(x)
