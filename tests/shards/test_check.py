"""Checks of a whole output: what ``validate_output`` catches, the summary ``inspect`` prints, the manifest.

Rows are synthetic (see ``conftest.py``): no model is needed.
"""
from __future__ import annotations

import json

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.shards.check import summarize_output, validate_output
from hyperlora_core.shards.read import read_output
from hyperlora_core.shards.write import shard_url
from hyperlora_core.shards import check_manifest
from schemas import CLIP_SHARD_SCHEMA, METRIC_COLUMNS, SCHEMA_VERSION_KEY

from .conftest import FRAMES, write_output


# ---- validation -------------------------------------------------------------------------------------
def test_a_complete_output_validates(out):
    write_output(out, [[0, 1, 2], [3, 4]], errors={1: [5]})
    manifest = {"schema_version": 1, "job": "augment", "config": {}, "model_hash": "abc123", "code_version": "0.1.0",
                "counts": {"planned": 6, "written": 5, "errors": 1, "shards": 2, "shards_skipped": 0},
                "timings": {"sample_s": 1.0}, "clips_per_s": 5.0}
    with fsspec.open(f"{out}/manifest.json", "w") as f:
        json.dump(manifest, f)
    report = validate_output(out)
    assert report.ok, report.summary()
    assert (report.shards, report.rows, report.error_shards, report.error_rows, report.planned) == (2, 5, 1, 1, 6)
    assert report.summary().endswith("5 rows, 1 error rows (1 error files) of 6 planned in 2 shards: ok")


def _rewrite(out: str, index: int, edit) -> str:
    """Replace shard ``index`` by ``edit(table)``, written with plain pyarrow (bypassing the builder's checks)."""
    url = shard_url(out, index)
    fs, path = fsspec.core.url_to_fs(url)
    with fs.open(path, "rb") as f:
        table = pq.read_table(f)
    with fs.open(path, "wb") as f:
        pq.write_table(edit(table), f)
    return url


def _problems(out: str) -> list[InputError]:
    report = validate_output(out)
    assert not report.ok
    return report.problems


def test_validate_catches_a_truncated_file(out):
    write_output(out, [[0, 1], [2, 3]])
    fs, path = fsspec.core.url_to_fs(shard_url(out, 1))
    fs.pipe(path, fs.cat(path)[:-100])
    (problem,) = [p for p in _problems(out) if p.problem == "unreadable file"]
    assert problem.source == shard_url(out, 1)


def test_validate_catches_a_missing_column_and_a_wrong_type(out):
    write_output(out, [[0, 1]])
    url = _rewrite(out, 0, lambda t: t.drop_columns(["fps"]).set_column(
        t.schema.get_field_index("seed") - 0, "seed", t.column("seed").cast(pa.float64())))
    found = {(p.problem, p.field) for p in _problems(out)}
    assert ("missing column", "fps") in found and ("wrong column type", "seed") in found
    assert all(p.source == url for p in _problems(out))


def test_validate_catches_a_length_that_does_not_match_the_arrays(out):
    write_output(out, [[0, 1, 2]])
    _rewrite(out, 0, lambda t: t.set_column(t.schema.get_field_index("length"), CLIP_SHARD_SCHEMA.field("length"),
                                            pa.array([FRAMES, FRAMES + 1, FRAMES], pa.int32())))
    problems = [p for p in _problems(out) if p.problem == "length mismatch"]
    assert {p.field for p in problems} == {"joints of 'clip_001'", "features of 'clip_001'"}
    assert problems[0].source == f"{shard_url(out, 0)}, row 1"
    assert problems[0].expected == f"length*66 = {(FRAMES + 1) * 66} values"


def test_validate_catches_non_finite_joints_and_a_newer_schema(out):
    write_output(out, [[0, 1]])

    def poison(t):
        joints = t.column("joints").to_pylist()
        joints[1][5] = float("nan")
        t = t.set_column(t.schema.get_field_index("joints"), CLIP_SHARD_SCHEMA.field("joints"),
                         pa.array(joints, pa.list_(pa.float32())))
        return t.replace_schema_metadata({SCHEMA_VERSION_KEY: b"4"})

    _rewrite(out, 0, poison)
    found = {(p.problem, p.field) for p in _problems(out)}
    assert ("non-finite values", "joints of 'clip_001'") in found
    assert ("unsupported schema version", SCHEMA_VERSION_KEY.decode()) in found


def test_validate_catches_duplicate_ids_across_shards(out):
    write_output(out, [[0, 1, 2], [2, 3]], planned=5)
    (problem,) = _problems(out)
    assert problem.problem == "duplicate clip_id" and problem.source == shard_url(out, 1)
    assert problem.found == f"1 ids also in {shard_url(out, 0)}, first 2"


def test_validate_reports_missing_shards_and_count_mismatch_against_the_plan(out):
    write_output(out, [[0, 1], [2, 3], [4, 5]], errors={0: [6]})
    fs, path = fsspec.core.url_to_fs(shard_url(out, 1))
    fs.rm(path)
    problems = {p.problem: p for p in _problems(out)}
    assert set(problems) == {"missing shards", "count mismatch"}
    assert problems["missing shards"].found == "1 missing: shard-000001.parquet"
    assert problems["count mismatch"].found == "4 rows + 1 error rows = 5"
    assert problems["count mismatch"].source == f"{out}/plan.json"


def test_validate_reports_shards_beyond_the_plan_and_a_bad_manifest(out):
    write_output(out, [[0], [1]], n_shards=1, planned=2)
    with fsspec.open(f"{out}/manifest.json", "w") as f:
        json.dump({"job": "augment"}, f)
    problems = {p.problem: p for p in _problems(out)}
    assert problems["shards outside the plan"].found == "shard-000001.parquet"
    assert problems["missing manifest key"].field == "schema_version"


def test_an_absent_output_is_one_clear_problem(tmp_path):
    (problem,) = _problems(str(tmp_path / "nothing"))
    assert problem.problem == "missing output"


# ---- summary ----------------------------------------------------------------------------------------
def test_summarize_output_counts_and_describes_the_metrics(out):
    write_output(out, [[0, 1, 2], [3, 4, 5]], errors={0: [6, 7]})
    s = summarize_output(out)
    assert (s["shards"], s["rows"], s["error_shards"], s["error_rows"]) == (2, 6, 1, 2)
    assert s["schema_versions"] == [3] and s["plan"] == {"planned": 8, "shards": 2} and s["manifest"] is None
    assert s["jobs"] == {"augment": 6}
    assert s["styles"] == {"(none)": 2, "Zombie": 2, "Chicken": 2}  # ids 0 and 3 are unstylized
    assert s["errors_by_stage"] == {"sample": 2} and s["error_examples"][0] == "sample: clip_006: boom 6"
    assert s["frames"] == {"mean": FRAMES, "min": FRAMES, "max": FRAMES}
    assert list(s["columns"]) == CLIP_SHARD_SCHEMA.names and s["columns"]["joints"] == "list<float>"
    values = read_output(out).metrics
    for m in METRIC_COLUMNS:
        x = values[m][~np.isnan(values[m])].astype(np.float64)
        stats = s["metrics"][m]
        assert stats["count"] == x.size
        assert stats["mean"] == pytest.approx(x.mean()) and stats["p95"] == pytest.approx(np.percentile(x, 95))
        assert stats["min"] == pytest.approx(x.min()) and stats["median"] == pytest.approx(np.median(x))
    assert s["metrics"]["style_similarity"]["count"] == 4  # NaN (null) rows are ignored
    scores = read_output(out).scores
    assert s["metrics"]["text_match_distance"]["mean"] == pytest.approx(float(scores["text_match_distance"].mean()))
    # make_row predicts the other style than the reference's: the run's SRA top-1 is 0 over the 4 styled rows
    assert s["style_recognition"] == {"rows": 4, "top1": 0.0}


# ---- manifest ---------------------------------------------------------------------------------------
def _manifest() -> dict:
    return {"schema_version": 2, "job": "augment", "config": {"variants": 2}, "model_hash": "h", "code_version": "0.1",
            "counts": {"planned": 4, "written": 3, "errors": 1, "shards": 1, "shards_skipped": 0},
            "timings": {"total_s": 2.0}, "clips_per_s": 1.5, "extra": "allowed"}


def test_check_manifest_accepts_a_complete_manifest_and_names_what_is_wrong():
    check_manifest(_manifest(), "m.json")
    check_manifest({**_manifest(), "clips_per_s": None}, "m.json")  # a rerun with nothing left to sample
    cases = [
        (lambda d: d.pop("model_hash"), "m.json: missing manifest key; field model_hash"),
        (lambda d: d.update(config=[]), "m.json: wrong manifest value; field config; expected an object; found a list"),
        (lambda d: d.update(schema_version=True), "field schema_version; expected an integer; found a boolean"),
        (lambda d: d["counts"].pop("shards_skipped"), "missing manifest key; field counts.shards_skipped"),
        (lambda d: d["counts"].update(written="3"), "field counts.written; expected an integer; found a string"),
    ]
    for change, message in cases:
        d = json.loads(json.dumps(_manifest()))
        change(d)
        with pytest.raises(InputError, match=message):
            check_manifest(d, "m.json")
