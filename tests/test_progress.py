"""Progress lines: done / planned, rate and ETA; a bar on a terminal, periodic plain lines elsewhere."""
from __future__ import annotations

import io

import pytest

from hyperlora_core.progress import Progress, choose_mode


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_plain_lines_come_at_most_every_period_and_once_at_the_end():
    clock, lines = Clock(), []
    with Progress(100, "augment sampling", "clips", every_s=10, log=lines.append, clock=clock, mode="plain") as p:
        for _ in range(10):
            clock.t += 4.0
            p.update(8)
    assert lines == [
        "augment sampling: 24/100 clips (24 %), 2.00 clips/s, ETA 00:38",
        "augment sampling: 48/100 clips (48 %), 2.00 clips/s, ETA 00:26",
        "augment sampling: 72/100 clips (72 %), 2.00 clips/s, ETA 00:14",
        "augment sampling: 80/100 clips (80 %), 2.00 clips/s, ETA 00:10",  # the closing line
    ]


def test_a_finished_count_reports_the_whole_time_and_hours_are_shown():
    clock, lines = Clock(), []
    p = Progress(3, "eval", "rows", log=lines.append, clock=clock, mode="plain")
    clock.t += 3725
    p.update(3)
    p.close()
    p.close()
    assert lines == ["eval: 3/3 rows (100 %), 0.00 rows/s, 1:02:05 in all"]


def test_a_terminal_gets_a_tqdm_bar_and_no_plain_lines():
    stream, lines = io.StringIO(), []
    with Progress(5, "export", "clips", stream=stream, log=lines.append, mode="bar") as p:
        p.update(5)
    assert lines == []
    assert "export" in stream.getvalue() and "5/5" in stream.getvalue()


def test_the_mode_follows_the_stream_unless_the_environment_says_otherwise(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.delenv("HYPERLORA_PROGRESS", raising=False)
    assert choose_mode(Tty()) == "bar" and choose_mode(io.StringIO()) == "plain"
    monkeypatch.setenv("HYPERLORA_PROGRESS", "off")
    assert choose_mode(Tty()) == "off"
    monkeypatch.setenv("HYPERLORA_PROGRESS", "loud")
    with pytest.raises(ValueError, match="HYPERLORA_PROGRESS: expected one of bar, plain, off, found 'loud'"):
        choose_mode(io.StringIO())
