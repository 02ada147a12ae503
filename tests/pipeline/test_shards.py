"""Output shards: row dicts -> validated Arrow table -> atomic Parquet file -> arrays, plus the checks
``validate_output`` makes on a whole output and the summary ``inspect`` prints.

Rows are synthetic (8 frames of random finite joints, 64-d embeddings): no model is needed.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline import shards as S
from hyperlora_core.pipeline.shards import (build_errors_table, build_shard_table, check_writable, errors_url,
                                            finished_shards, list_shards, read_output, read_shard, shard_name,
                                            shard_url, summarize_output, validate_output, write_table_atomic)
from schemas import (CLIP_SHARD_SCHEMA, ERRORS_SCHEMA, ERRORS_VERSION_KEY, METRIC_COLUMNS, SCHEMA_VERSION_KEY,
                     check_manifest)

REPO = Path(__file__).resolve().parents[2]
FRAMES = 8
STYLES = ("Chicken", "Zombie")


def make_row(i: int, *, frames: int = FRAMES, style: bool = True, features: bool = True) -> dict:
    """One clip row as the pipeline's worker hands it over: arrays as ndarrays, None where unstylized."""
    rng = np.random.default_rng(i)
    row = {
        "clip_id": i, "name": f"clip_{i:03d}", "job": "augment", "prompt_id": f"p{i % 3}",
        "prompt": f"a person walks {i}", "style_id": f"ref_{i % 2}" if style else None,
        "style_label": STYLES[i % 2] if style else None, "source_id": None, "variant": i % 2, "seed": 1000 + i,
        "length": frames, "fps": 20.0,
        "style_embedding": rng.normal(size=64).astype(np.float32) if style else None,
        "generated_style_embedding": rng.normal(size=64).astype(np.float32),
        "joints": rng.normal(size=(frames, 22, 3)).astype(np.float32),
        "features": rng.normal(size=(frames, 263)).astype(np.float32) if features else None,
        "sampler": {"steps": 50, "w_text": 7.5}, "model_hash": "abc123",
    }
    for m in METRIC_COLUMNS:
        row[m] = float(rng.uniform())
    row["style_similarity"] = float(rng.uniform(-1, 1)) if style else None
    return row


def make_error(i: int, stage: str = "sample") -> dict:
    return {"clip_id": i, "name": f"clip_{i:03d}", "job": "augment", "prompt_id": "p0", "style_id": "ref_0",
            "source_id": None, "variant": 0, "seed": 1000 + i, "stage": stage, "error": f"boom {i}"}


def write_output(out: str, shards: list[list[int]], errors: dict[int, list[int]] | None = None,
                 planned: int | None = None, n_shards: int | None = None) -> None:
    """A small pipeline output: shard k holds rows ``shards[k]``, errors/k the ids ``errors[k]``, plus plan.json."""
    for k, ids in enumerate(shards):
        write_table_atomic(build_shard_table([make_row(i, style=i % 3 != 0) for i in ids]), shard_url(out, k))
    for k, ids in (errors or {}).items():
        write_table_atomic(build_errors_table([make_error(i) for i in ids]), errors_url(out, k))
    total = sum(map(len, shards)) + sum(map(len, (errors or {}).values()))
    plan = {"planned": total if planned is None else planned, "shards": len(shards) if n_shards is None else n_shards}
    with fsspec.open(f"{out.rstrip('/')}/plan.json", "w") as f:
        json.dump(plan, f)


@pytest.fixture
def mem_url():
    """A fresh ``memory://`` folder, removed afterwards (the memory filesystem is process-wide)."""
    url = f"memory://shards-{uuid.uuid4().hex}"
    yield url
    fs, path = fsspec.core.url_to_fs(url)
    if fs.exists(path):
        fs.rm(path, recursive=True)


@pytest.fixture(params=["local", "memory"])
def out(request, tmp_path, mem_url):
    return str(tmp_path / "run") if request.param == "local" else mem_url


# ---- names ------------------------------------------------------------------------------------------
def test_shard_names_are_zero_padded_and_joined_with_slashes():
    assert shard_name(123) == "shard-000123.parquet"
    assert shard_url("memory://bucket/run/", 5) == "memory://bucket/run/shards/shard-000005.parquet"
    assert errors_url("s3://b/run", 7) == "s3://b/run/errors/shard-000007.parquet"
    assert shard_url("/data/run", 0) == "/data/run/shards/shard-000000.parquet"
    with pytest.raises(InputError, match="bad shard index"):
        shard_name(-1)


# ---- round trip -------------------------------------------------------------------------------------
def test_rows_round_trip_through_table_file_and_arrays(out):
    rows = [make_row(0), make_row(1, style=False, features=False), make_row(2)]
    rows[2]["joints"] = rows[2]["joints"].reshape(-1)  # flat joints are accepted as well
    table = build_shard_table(rows)
    assert table.schema.equals(CLIP_SHARD_SCHEMA, check_metadata=True)
    url = write_table_atomic(table, shard_url(out, 3))
    assert url == shard_url(out, 3) and finished_shards(out) == {3}
    back = read_shard(url)
    assert len(back) == 3
    np.testing.assert_array_equal(back.clip_id, [0, 1, 2])
    assert back.clip_id.dtype == np.int64 and back.lengths.dtype == np.int32
    assert back.names == ["clip_000", "clip_001", "clip_002"] and back.jobs == ["augment"] * 3
    assert back.prompts == [r["prompt"] for r in rows] and back.prompt_ids == [r["prompt_id"] for r in rows]
    assert back.style_ids == ["ref_0", None, "ref_0"] and back.style_labels == ["Chicken", None, "Chicken"]
    assert back.source_ids == [None] * 3
    np.testing.assert_array_equal(back.variants, [0, 1, 0])
    np.testing.assert_array_equal(back.seeds, [1000, 1001, 1002])
    np.testing.assert_array_equal(back.fps, np.full(3, 20, np.float32))
    for i, row in enumerate(rows):
        assert back.joints[i].dtype == np.float32 and back.joints[i].shape == (FRAMES, 22, 3)
        np.testing.assert_array_equal(back.joints[i], np.reshape(row["joints"], (FRAMES, 22, 3)))
        np.testing.assert_array_equal(back.generated_style_embedding[i], row["generated_style_embedding"])
    np.testing.assert_array_equal(back.features[0], rows[0]["features"])
    assert back.features[1] is None
    assert back.style_embedding.shape == (3, 64) and np.isnan(back.style_embedding[1]).all()
    np.testing.assert_array_equal(back.style_embedding[0], rows[0]["style_embedding"])
    for m in METRIC_COLUMNS:
        expected = np.array([np.nan if r[m] is None else r[m] for r in rows], np.float32)
        np.testing.assert_array_equal(back.metrics[m], expected)  # NaN where null
    assert back.sampler == [{"steps": 50, "w_text": 7.5}] * 3 and back.model_hash == ["abc123"] * 3


def test_an_empty_shard_is_a_valid_finished_shard(out):
    # A shard whose clips all failed is still written, so that a rerun sees it as done.
    write_table_atomic(build_shard_table([]), shard_url(out, 0))
    write_table_atomic(build_errors_table([make_error(0), make_error(1, "decode")]), errors_url(out, 0))
    with fsspec.open(f"{out}/plan.json", "w") as f:
        json.dump({"planned": 2, "shards": 1}, f)
    assert len(read_shard(shard_url(out, 0))) == 0
    report = validate_output(out)
    assert report.ok, report.summary()
    assert (report.rows, report.error_rows) == (0, 2)


def test_read_output_concatenates_shards_in_index_order(out):
    write_table_atomic(build_shard_table([make_row(5), make_row(6)]), shard_url(out, 1))
    write_table_atomic(build_shard_table([make_row(0, style=False)]), shard_url(out, 0))
    both = read_output(out)
    np.testing.assert_array_equal(both.clip_id, [0, 5, 6])
    assert both.style_embedding.shape == (3, 64) and np.isnan(both.style_embedding[0]).all()
    assert [j.shape for j in both.joints] == [(FRAMES, 22, 3)] * 3
    assert list_shards(out) == [shard_url(out, 0), shard_url(out, 1)]


# ---- build rejects bad rows -------------------------------------------------------------------------
@pytest.mark.parametrize("change, message", [
    (lambda r: r.update(joints=np.zeros((FRAMES, 22, 2), np.float32)),
     r"row 1 \(clip 'clip_001'\): wrong shape; field joints; expected \(8, 22, 3\)"),
    (lambda r: r.update(joints=np.zeros(FRAMES * 66 - 3, np.float32)),
     r"row 1 \(clip 'clip_001'\): length mismatch; field joints; expected length\*66 = 528 values; found 525"),
    (lambda r: r.update(length=9), r"row 1 \(clip 'clip_001'\): wrong shape; field joints; expected \(9, 22, 3\)"),
    (lambda r: r["joints"].__setitem__((3, 4, 1), np.nan),
     r"row 1 \(clip 'clip_001'\): non-finite values; field joints; .*found 1 NaN and 0 inf values, first in frame 3"),
    (lambda r: r["features"].__setitem__((0, 0), np.inf), r"non-finite values; field features"),
    (lambda r: r.update(features=np.zeros((FRAMES, 262))), r"wrong shape; field features"),
    (lambda r: r.pop("model_hash"), r"row 1 \(clip 'clip_001'\): missing field; field model_hash"),
    (lambda r: r.update(seed=None), r"null value; field seed"),
    (lambda r: r.update(seed=1.5), r"wrong type; field seed; expected an integer"),
    (lambda r: r.update(job="restyle"), r"unknown value; field job; expected augment \| transfer; found 'restyle'"),
    (lambda r: r.update(name="../etc"), r"unsafe name; field name"),
    (lambda r: r.update(foot_skatig_ratio=0.1), r"unknown field; field foot_skatig_ratio"),
    (lambda r: r.update(sampler="[1, 2]"), r"bad JSON; field sampler; expected a JSON object"),
    (lambda r: r.update(fps=0.0), r"out of range; field fps"),
    (lambda r: r.update(style_embedding=np.zeros(32, np.float32)),
     r"row 1 \(clip 'clip_001'\): inconsistent embedding sizes; field style_embedding; expected 64 values like row 0"),
])
def test_build_names_the_clip_and_field_of_a_bad_row(change, message):
    rows = [make_row(0), make_row(1)]
    change(rows[1])
    with pytest.raises(InputError, match=message):
        build_shard_table(rows)


def test_error_tables_round_trip_and_refuse_unknown_stages(tmp_path):
    table = build_errors_table([make_error(3), make_error(4, "metrics")])
    assert table.schema.equals(ERRORS_SCHEMA, check_metadata=True)
    assert table.schema.metadata[ERRORS_VERSION_KEY] == b"1"
    assert table.column("stage").to_pylist() == ["sample", "metrics"]
    with pytest.raises(InputError, match=r"row 0 \(clip 'clip_003'\): unknown value; field stage"):
        build_errors_table([make_error(3, "render")])


# ---- atomic writing ---------------------------------------------------------------------------------
def test_an_atomic_write_leaves_only_the_final_file(out):
    write_table_atomic(build_shard_table([make_row(0)]), shard_url(out, 2))
    write_table_atomic(build_shard_table([make_row(1)]), shard_url(out, 2))  # a rewrite replaces it
    fs, path = fsspec.core.url_to_fs(f"{out}/shards")
    assert [p.rsplit("/", 1)[-1] for p in fs.ls(path, detail=False)] == ["shard-000002.parquet"]
    np.testing.assert_array_equal(read_shard(shard_url(out, 2)).clip_id, [1])


def test_finished_shards_ignore_temporary_and_foreign_files(out):
    write_table_atomic(build_shard_table([make_row(0)]), shard_url(out, 0))
    fs, path = fsspec.core.url_to_fs(f"{out}/shards")
    fs.pipe(f"{path}/.shard-000001.parquet.tmp-{uuid.uuid4().hex}", b"PAR1 half a file")
    fs.pipe(f"{path}/notes.txt", b"hi")
    assert finished_shards(out) == {0}
    assert list_shards(out) == [shard_url(out, 0)]
    report = validate_output(out)
    assert report.ok and report.shards == 1
    assert any("1 temporary files of interrupted writes" in n for n in report.notes)
    assert finished_shards(f"{out}/elsewhere") == set()


def test_a_writer_killed_mid_file_leaves_no_final_file(out, monkeypatch):
    def dies_midway(table, where, **kwargs):
        where.write(b"PAR1 partial")
        raise KeyboardInterrupt  # not caught: like a killed process, nothing gets cleaned up

    monkeypatch.setattr(S.pq, "write_table", dies_midway)
    with pytest.raises(KeyboardInterrupt):
        write_table_atomic(build_shard_table([make_row(0)]), shard_url(out, 0))
    fs, path = fsspec.core.url_to_fs(f"{out}/shards")
    assert not fs.exists(f"{path}/shard-000000.parquet")
    assert [p.rsplit("/", 1)[-1].startswith(".shard-000000.parquet.tmp-") for p in fs.ls(path, detail=False)] == [True]
    assert finished_shards(out) == set()


def test_unwritable_outputs_are_refused_naming_the_url(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    url = str(tmp_path / "file" / "run" / "shards" / "shard-000000.parquet")
    with pytest.raises(InputError, match=rf"{tmp_path / 'file'}/run/shards/shard-000000.parquet: cannot write"):
        write_table_atomic(build_shard_table([make_row(0)]), url)
    with pytest.raises(InputError, match=rf"{tmp_path / 'file' / 'run'}: output not writable; .*found \w+Error"):
        check_writable(str(tmp_path / "file" / "run"))
    with pytest.raises(InputError, match="unsupported URL"):
        check_writable("nosuchproto://x/y")


def test_check_writable_leaves_nothing_behind(out):
    check_writable(out)
    fs, path = fsspec.core.url_to_fs(out)
    assert fs.ls(path, detail=False) == []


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
        return t.replace_schema_metadata({SCHEMA_VERSION_KEY: b"3"})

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
    assert s["schema_versions"] == [2] and s["plan"] == {"planned": 8, "shards": 2} and s["manifest"] is None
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


# ---- readable without this project ------------------------------------------------------------------
_PLAIN_READER = textwrap.dedent("""
    import importlib.util, json, os, sys
    repo, shard, out = sys.argv[1:4]
    # Drop the editable install's finder too, so this process cannot import the project at all.
    sys.meta_path[:] = [f for f in sys.meta_path if "__editable__" not in getattr(f, "__module__", "")]
    assert importlib.util.find_spec("hyperlora_core") is None
    assert repo not in [os.path.realpath(p or ".") for p in sys.path], sys.path
    import numpy as np, pandas as pd, pyarrow.parquet as pq
    table = pq.read_table(shard)
    frame = pd.read_parquet(shard)
    a = np.asarray(table.column("joints")[1].as_py(), np.float32).reshape(table.column("length")[1].as_py(), 22, 3)
    b = np.asarray(frame["joints"].iloc[1], np.float32).reshape(int(frame["length"].iloc[1]), 22, 3)
    np.save(out + "/pyarrow.npy", a)
    np.save(out + "/pandas.npy", b)
    print(json.dumps({"version": table.schema.metadata[b"hyperlora.schema_version"].decode(),
                      "columns": list(frame.columns), "rows": len(frame)}))
""")


def test_a_shard_reads_with_plain_pyarrow_and_pandas_outside_the_project(tmp_path):
    rows = [make_row(0), make_row(1)]
    url = write_table_atomic(build_shard_table(rows), shard_url(str(tmp_path / "run"), 0))
    result = subprocess.run([sys.executable, "-I", "-c", _PLAIN_READER, str(REPO), url, str(tmp_path)],
                            check=False, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info == {"version": "2", "columns": CLIP_SHARD_SCHEMA.names, "rows": 2}
    for reader in ("pyarrow", "pandas"):
        np.testing.assert_array_equal(np.load(tmp_path / f"{reader}.npy"), rows[1]["joints"])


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
