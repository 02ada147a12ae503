"""ReadReport: strict mode raises the first problem; otherwise problems are recorded and summarised."""
from __future__ import annotations

import pytest

from hyperlora_core.data import ReadReport, Skipped
from hyperlora_core.errors import InputError


def test_problem_raises_in_strict_mode_and_records_otherwise():
    err = InputError("a.npy", "wrong shape", found="(3,)")
    with pytest.raises(InputError, match="a.npy: wrong shape"):
        ReadReport().problem(err, strict=True)
    report = ReadReport()
    report.problem(err, strict=False)
    assert report.skipped == [Skipped("a.npy", "a.npy: wrong shape; found (3,)", "wrong shape")]
    assert report.problems == 1 and not report.ok


def test_missing_ids_raise_for_their_file_in_strict_mode():
    with pytest.raises(InputError, match="dir/7.npy: missing file; field id 7"):
        ReadReport().add_missing("7", "dir/7.npy", strict=True)


def test_summary_counts_per_kind_and_shows_a_few_missing_examples():
    report = ReadReport(loaded=5)
    for name, kind in [("a", "wrong shape"), ("b", "non-finite values"), ("c", "wrong shape")]:
        report.problem(InputError(name, kind), strict=False)
    for i in range(8):
        report.add_missing(f"id{i}", f"id{i}.npy", strict=False)
    report.filtered = 2
    report.note("used the filtered name dictionary")
    lines = report.summary(examples=3).splitlines()
    assert lines == [
        "loaded: 5",
        "skipped: 3 (wrong shape: 2, non-finite values: 1)",
        "missing: 8 listed but without a file (e.g. id0, id1, id2, ...)",
        "filtered: 2 left out by the frame-range filter",
        "note: used the filtered name dictionary",
    ]


def test_merge_adds_counts_and_keeps_notes_once():
    a, b = ReadReport(loaded=1, notes=["n"]), ReadReport(loaded=2, missing=["x"], notes=["n"], filtered=1)
    a.merge(b)
    assert (a.loaded, a.missing, a.filtered, a.notes) == (3, ["x"], 1, ["n"])
    assert ReadReport().ok and ReadReport().summary().startswith("loaded: 0")
