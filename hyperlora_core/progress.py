"""Progress a person can read: items done / planned, rate and ETA (docs/design.md §5, Outputs).

On a terminal it is a tqdm bar on stderr. Anywhere else (CI logs, ``ray job submit``, a redirected file)
a bar would be one long line of carriage returns, so it prints a plain line at most every ``every_s``
seconds and one at the end:

    augment: 32/128 clips (25 %), 3.41 clips/s, ETA 00:28

``HYPERLORA_PROGRESS=bar|plain|off`` overrides the choice (``off`` for nested or quiet use).
"""
from __future__ import annotations

import os
import sys
import time
from typing import Callable, TextIO

MODES = ("bar", "plain", "off")
ENV = "HYPERLORA_PROGRESS"


def _format_eta(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def choose_mode(stream: TextIO) -> str:
    forced = os.environ.get(ENV, "").strip().lower()
    if forced:
        if forced not in MODES:
            raise ValueError(f"{ENV}: expected one of {', '.join(MODES)}, found {forced!r}")
        return forced
    isatty = getattr(stream, "isatty", None)
    return "bar" if isatty is not None and isatty() else "plain"


class Progress:
    """Count ``total`` items of kind ``unit`` under the label ``desc``; use as a context manager."""

    def __init__(self, total: int, desc: str, unit: str = "clips", *, every_s: float = 10.0,
                 stream: TextIO | None = None, log: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, mode: str | None = None):
        if total < 0:
            raise ValueError(f"Progress({desc!r}): total must be >= 0, found {total}")
        self.total, self.desc, self.unit, self.every_s = int(total), desc, unit, float(every_s)
        self.stream = stream if stream is not None else sys.stderr
        self.log = log or (lambda line: print(line, file=self.stream, flush=True))
        self.clock = clock
        self.mode = mode or choose_mode(self.stream)
        self.done = 0
        self.started = clock()
        self._last_line = self.started
        self._closed = False
        self._bar = None
        if self.mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=desc, unit=f" {unit}", file=self.stream, dynamic_ncols=True,
                             smoothing=0.1)

    def line(self) -> str:
        """The plain progress line for the count so far."""
        elapsed = max(self.clock() - self.started, 1e-9)
        rate = self.done / elapsed
        pct = 100.0 * self.done / self.total if self.total else 100.0
        text = f"{self.desc}: {self.done}/{self.total} {self.unit} ({pct:.0f} %), {rate:.2f} {self.unit}/s"
        left = self.total - self.done
        if left > 0:
            text += f", ETA {_format_eta(left / rate)}" if rate > 0 else ", ETA unknown"
        else:
            text += f", {_format_eta(elapsed)} in all"
        return text

    def update(self, n: int = 1, note: str | None = None) -> None:
        self.done += int(n)
        if self._bar is not None:
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(n)
        elif self.mode == "plain" and self.done < self.total and self.clock() - self._last_line >= self.every_s:
            self._last_line = self.clock()
            self.log(self.line() + (f" [{note}]" if note else ""))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.mode == "plain":
            self.log(self.line())

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
