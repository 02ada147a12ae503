"""Output shards, the write side: names, row dicts -> validated Arrow table -> atomic Parquet file, listing.

Rows are synthetic (see ``conftest.py``): no model is needed.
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
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.shards import write as S
from hyperlora_core.shards.check import validate_output
from hyperlora_core.shards.read import read_shard
from hyperlora_core.shards.write import (build_errors_table, build_shard_table, check_writable, errors_url,
                                            finished_shards, list_shards, shard_name, shard_url, write_table_atomic)
from schemas import CLIP_SHARD_SCHEMA, ERRORS_SCHEMA, ERRORS_VERSION_KEY

from .conftest import FRAMES, make_error, make_row

REPO = Path(__file__).resolve().parents[2]


# ---- names ------------------------------------------------------------------------------------------
def test_shard_names_are_zero_padded_and_joined_with_slashes():
    assert shard_name(123) == "shard-000123.parquet"
    assert shard_url("memory://bucket/run/", 5) == "memory://bucket/run/shards/shard-000005.parquet"
    assert errors_url("s3://b/run", 7) == "s3://b/run/errors/shard-000007.parquet"
    assert shard_url("/data/run", 0) == "/data/run/shards/shard-000000.parquet"
    for bad in (-1, True, 1.5, "3"):
        with pytest.raises(InputError) as err:
            shard_name(bad)
        assert str(err.value) == f"shard index: bad shard index; expected an integer >= 0; found {bad!r}"
    assert shard_name(np.int64(7)) == "shard-000007.parquet" and shard_name(0) == "shard-000000.parquet"


def test_a_list_column_of_2_to_the_31_values_is_refused_before_anything_is_copied():
    """Arrow's list offsets are int32: the guard counts sizes first (stand-ins here: no 8 GB array is made)."""
    from types import SimpleNamespace

    with pytest.raises(InputError) as err:
        S._list_array([SimpleNamespace(size=2**31 - 1), SimpleNamespace(size=1)])
    assert str(err.value) == ("shard: shard too large; expected fewer than 2**31 values per list column; "
                              "found 2147483648; write smaller shards")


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
    (lambda r: r.update(style_ref_prob=1.5), r"out of range; field style_ref_prob; expected 0.0 to 1.0"),
    (lambda r: r.update(text_match_distance=float("nan")), r"out of range; field text_match_distance"),
    (lambda r: r.update(style_pred_label=3), r"wrong type; field style_pred_label; expected a string"),
    (lambda r: r.update(style_embedding=np.zeros(32, np.float32)),
     r"row 1 \(clip 'clip_001'\): inconsistent embedding sizes; field style_embedding; expected 64 values like row 0"),
    # full messages: where, problem, field, expected, found
    (lambda r: r.update(fps="20"), r"^row 1 \(clip 'clip_001'\): wrong type; field fps; expected a number; found str '20'$"),
    (lambda r: r.update(fps=True), r"^row 1 \(clip 'clip_001'\): wrong type; field fps; expected a number; found bool True$"),
    (lambda r: r.update(joints=[[0.0, 1.0], [0.0]]),
     r"^row 1 \(clip 'clip_001'\): wrong shape; field joints; expected a numeric array; found .*inhomogeneous"),
    (lambda r: r.update(joints=np.array(["a"] * (FRAMES * 66))),
     r"^row 1 \(clip 'clip_001'\): wrong dtype; field joints; expected real numbers; found <U1$"),
    (lambda r: r.update(sampler={"w_text": object()}),
     r"^row 1 \(clip 'clip_001'\): wrong type; field sampler; expected JSON-serialisable settings; found Object of "),
    (lambda r: r.update(sampler=None),
     r"^row 1 \(clip 'clip_001'\): missing field; field sampler; expected a JSON object \(string or dict\); "
     r"found NoneType None$"),
    (lambda r: r.update(sampler=3),
     r"^row 1 \(clip 'clip_001'\): wrong type; field sampler; expected a JSON object \(string or dict\); found int 3$"),
    (lambda r: r.update(sampler="{"), r"^row 1 \(clip 'clip_001'\): bad JSON; field sampler; expected a JSON object; found Expecting property name "
     r"enclosed in double quotes: line 1 column 2 \(char 1\)$"),
    (lambda r: r.update(sampler="[1, 2]"), r"^row 1 \(clip 'clip_001'\): bad JSON; field sampler; expected a JSON object; found list$"),
])
def test_build_names_the_clip_and_field_of_a_bad_row(change, message):
    rows = [make_row(0), make_row(1)]
    change(rows[1])
    with pytest.raises(InputError, match=message):
        build_shard_table(rows)


def test_sampler_settings_given_as_a_dict_are_stored_as_sorted_json_and_a_string_as_given():
    rows = [make_row(0), make_row(1)]
    rows[0]["sampler"] = {"w_text": 3.0, "steps": 20}
    rows[1]["sampler"] = '{"w_text": 3.0,   "steps": 20}'
    table = build_shard_table(rows)
    assert table.column("sampler").to_pylist() == ['{"steps": 20, "w_text": 3.0}', '{"w_text": 3.0,   "steps": 20}']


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


def test_a_writer_interrupted_mid_file_leaves_no_final_file_and_removes_its_temporary(out, monkeypatch):
    # (A SIGKILLed writer cannot clean up: the temporary file it leaves is skipped, see the test above.)
    def dies_midway(table, where, **kwargs):
        where.write(b"PAR1 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(S.pq, "write_table", dies_midway)
    with pytest.raises(KeyboardInterrupt):
        write_table_atomic(build_shard_table([make_row(0)]), shard_url(out, 0))
    fs, path = fsspec.core.url_to_fs(f"{out}/shards")
    assert not fs.exists(f"{path}/shard-000000.parquet")
    assert fs.ls(path, detail=False) == []
    assert finished_shards(out) == set()


def test_unwritable_outputs_are_refused_naming_the_url(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    url = str(tmp_path / "file" / "run" / "shards" / "shard-000000.parquet")
    with pytest.raises(InputError, match=rf"{tmp_path / 'file'}/run/shards/shard-000000.parquet: cannot write"):
        write_table_atomic(build_shard_table([make_row(0)]), url)
    with pytest.raises(InputError) as err:
        check_writable(str(tmp_path / "file" / "run"))
    assert str(err.value) == (f"{tmp_path / 'file' / 'run'}: output not writable; expected a folder or URL this "
                              f"process can write; found NotADirectoryError: [Errno 20] Not a directory: "
                              f"'{tmp_path / 'file' / 'run'}'")
    with pytest.raises(InputError, match="unsupported URL"):
        check_writable("nosuchproto://x/y")


def test_a_refused_output_leaves_no_folder_the_probe_made(tmp_path):
    # The parent is made, the 300-character last name is refused: the made parent goes again.
    with pytest.raises(InputError, match="output not writable; .*found OSError: .*File name too long"):
        check_writable(str(tmp_path / "new" / ("a" * 300)))
    assert list(tmp_path.iterdir()) == []


def test_check_writable_leaves_nothing_behind(out):
    fs, path = fsspec.core.url_to_fs(out)
    fs.makedirs(path, exist_ok=True)  # an existing output folder stays, empty
    check_writable(out)
    assert fs.ls(path, detail=False) == []
    check_writable(f"{out}/new/run")  # folders the probe made are removed again
    assert fs.ls(path, detail=False) == []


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
    assert info == {"version": "3", "columns": CLIP_SHARD_SCHEMA.names, "rows": 2}
    for reader in ("pyarrow", "pandas"):
        np.testing.assert_array_equal(np.load(tmp_path / f"{reader}.npy"), rows[1]["joints"])
