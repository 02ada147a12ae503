"""Clip libraries: .npy folders, HumanML3D directories and Parquet shards, local or on any fsspec URL."""
from __future__ import annotations

import uuid

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hyperlora_core.data import ClipRecord, read_clip_library, write_clip_shard
from hyperlora_core.errors import InputError
from hyperlora_core.motion import features_to_joints
from schemas.clip_shard import CLIP_SHARD_SCHEMA, CLIP_SHARD_VERSION, SCHEMA_VERSION_KEY


@pytest.fixture
def mem_url():
    """A fresh ``memory://`` folder, removed afterwards (the memory filesystem is process-wide)."""
    url = f"memory://clips-{uuid.uuid4().hex}"
    yield url
    fs, path = fsspec.core.url_to_fs(url)
    if fs.exists(path):
        fs.rm(path, recursive=True)


def _records(build, n=3, frames=50):
    out = []
    for i in range(n):
        joints = np.random.default_rng(i).normal(size=(frames + i, 22, 3)).astype(np.float32)
        meta = {"prompt": f"a person does thing {i}", "style_label": "Chicken", "seed": 100 + i}
        out.append(ClipRecord(f"clip_{i}", build.features(frames + i, seed=i), joints if i % 2 == 0 else None,
                              "test", meta))
    return out


# ---- .npy folders ----------------------------------------------------------------------------
def test_a_folder_of_features_and_joints_is_told_apart_by_shape(tmp_path, build, synthetic_joints):
    np.save(tmp_path / "a_features.npy", build.features(60, dtype=np.float64))
    np.save(tmp_path / "b_joints.npy", synthetic_joints(0, frames=61).astype(np.float32))
    library = read_clip_library(tmp_path)
    assert library.kind == "npy"
    records = {r.name: r for r in library}
    assert records["a_features"].features.shape == (60, 263) and records["a_features"].features.dtype == np.float32
    # joints_to_features drops one frame; the raw positions do not align with features, so they are not kept
    assert records["b_joints"].features.shape == (60, 263) and records["b_joints"].joints is None
    assert records["a_features"].source == str(tmp_path / "a_features.npy")
    assert library.report.loaded == 2 and library.report.ok


def test_real_joints_convert_to_features_close_to_the_released_ones(hml_fixture):
    (record,) = list(read_clip_library(hml_fixture / "new_joints"))
    released = np.load(hml_fixture / "new_joint_vecs" / "012314.npy")
    assert record.features.shape == (169, 263)
    np.testing.assert_allclose(record.features, released[:169], atol=0.05)


def test_bad_npy_files_are_skipped_with_their_name_and_problem(tmp_path, build):
    np.save(tmp_path / "good.npy", build.features(60))
    np.save(tmp_path / "shape.npy", np.zeros((60, 24, 3)))
    np.save(tmp_path / "pickled.npy", np.array([None, {"a": 1}], dtype=object), allow_pickle=True)
    np.save(tmp_path / "short.npy", build.features(10))
    np.save(tmp_path / "short_joints.npy", np.zeros((40, 22, 3)))  # 40 joint frames give only 39 features
    library = read_clip_library(tmp_path)
    assert [r.name for r in library] == ["good"]
    details = "\n".join(library.report.details())
    assert f"{tmp_path / 'shape.npy'}: wrong shape; expected features (T, 263) or joints (T, 22, 3)" in details
    assert f"{tmp_path / 'pickled.npy'}: unreadable file" in details
    assert f"{tmp_path / 'short.npy'}: too few frames" in details
    assert f"{tmp_path / 'short_joints.npy'}: too few frames; expected at least 41 frames" in details
    with pytest.raises(InputError, match="pickled.npy: unreadable file"):
        list(read_clip_library(tmp_path, strict=True))


def test_npy_folders_work_on_fsspec_urls(mem_url, build):
    fs, path = fsspec.core.url_to_fs(mem_url)
    with fs.open(f"{path}/m.npy", "wb") as f:
        np.save(f, build.features(45))
    (record,) = list(read_clip_library(mem_url))
    assert record.name == "m" and record.length == 45 and record.source.startswith("memory://")


# ---- HumanML3D directories -------------------------------------------------------------------
def test_a_humanml3d_directory_yields_features_with_aligned_joints(hml_fixture):
    library = read_clip_library(hml_fixture)
    assert library.kind == "humanml3d"
    (record,) = list(library)
    assert record.name == "012314" and record.features.shape == (170, 263) and record.joints.shape == (170, 22, 3)
    np.testing.assert_array_equal(record.joints, np.load(hml_fixture / "new_joints" / "012314.npy"))


# ---- Parquet shards ----------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["local", "memory"])
def test_shards_round_trip_through_write_and_read(where, tmp_path, mem_url, build):
    url = str(tmp_path / "out" / "shard-00000.parquet") if where == "local" else f"{mem_url}/shard-00000.parquet"
    records = _records(build)
    assert write_clip_shard(records, url) == url
    library = read_clip_library(url)
    assert library.kind == "parquet"
    back = list(library)
    assert [r.name for r in back] == ["clip_0", "clip_1", "clip_2"]
    for original, read in zip(records, back):
        np.testing.assert_array_equal(read.features, original.features)
        # schema v2 always stores joints: a features-only record gets the joints its features describe
        expected = features_to_joints(original.features) if original.joints is None else original.joints
        np.testing.assert_array_equal(read.joints, expected)
    # v2 columns the record did not set come back with the writer's defaults (NaN metrics are left out)
    assert back[1].meta == {"clip_id": 1, "job": "augment", "prompt_id": "clip_1", "prompt": "a person does thing 1",
                            "style_label": "Chicken", "variant": 0, "seed": 101}
    assert back[2].source.endswith("shard-00000.parquet, row 2")


def test_written_shards_carry_the_project_schema_and_its_version(tmp_path, build):
    path = tmp_path / "s.parquet"
    write_clip_shard(_records(build, n=1), path)
    table = pq.read_table(path)
    assert table.schema.remove_metadata().equals(CLIP_SHARD_SCHEMA.remove_metadata())
    assert table.schema.metadata[SCHEMA_VERSION_KEY] == str(CLIP_SHARD_VERSION).encode() == b"3"
    assert table.column("length").to_pylist() == [50] and len(table.column("features")[0]) == 50 * 263
    assert len(table.column("joints")[0]) == 50 * 22 * 3


def test_version_1_shards_still_read_with_their_style_columns_renamed(tmp_path, build):
    v1 = pa.schema([("clip_id", pa.int64()), ("name", pa.string()), ("prompt", pa.string()), ("style", pa.string()),
                    ("style_ref", pa.string()), ("length", pa.int32()), ("features", pa.list_(pa.float32())),
                    ("joints", pa.list_(pa.float32()))], metadata={SCHEMA_VERSION_KEY: b"1"})
    pq.write_table(pa.table({"clip_id": [7], "name": ["old"], "prompt": ["walks"], "style": ["Chicken"],
                             "style_ref": ["ref_3"], "length": [50], "features": [build.features(50).ravel()],
                             "joints": [None]}, schema=v1), tmp_path / "v1.parquet")
    (record,) = list(read_clip_library(tmp_path / "v1.parquet"))
    assert record.joints is None and record.features.shape == (50, 263)
    assert record.meta == {"clip_id": 7, "prompt": "walks", "style_label": "Chicken", "style_id": "ref_3"}
    # and it writes back as the current version with those names
    write_clip_shard([record], tmp_path / "v2.parquet")
    table = pq.read_table(tmp_path / "v2.parquet")
    assert table.column("style_label").to_pylist() == ["Chicken"] and table.column("style_id").to_pylist() == ["ref_3"]


def test_v2_rows_without_features_read_through_their_joints(tmp_path, synthetic_joints):
    from hyperlora_core.shards.write import build_shard_table, shard_url, write_table_atomic

    joints = synthetic_joints(3, frames=61).astype(np.float32)
    row = {"clip_id": 0, "name": "gen_0", "job": "augment", "prompt_id": "p0", "prompt": "walks", "variant": 0,
           "seed": 5, "length": 61, "fps": 20.0, "generated_style_embedding": np.zeros(4, np.float32),
           "joints": joints, "sampler": "{}", "model_hash": "h", "foot_skating_ratio": 0.0, "ground_penetration": 0.0,
           "mean_jerk": 1.0, "foot_contact_ratio": 0.5, "root_path_length": 1.0, "mean_speed": 0.2}
    write_table_atomic(build_shard_table([row]), shard_url(str(tmp_path / "run"), 0))
    library = read_clip_library(tmp_path / "run")  # a pipeline output folder reads through shards/
    assert library.kind == "parquet"
    (record,) = list(library)
    # like a joints .npy: converted to features, one frame shorter, so the joints are not kept
    assert record.features.shape == (60, 263) and record.joints is None
    assert record.meta["prompt_id"] == "p0" and record.meta["seed"] == 5 and record.meta["mean_jerk"] == 1.0


def test_a_directory_of_shards_is_read_in_name_order(mem_url, build):
    write_clip_shard(_records(build, n=2), f"{mem_url}/part-1.parquet")
    write_clip_shard(_records(build, n=1), f"{mem_url}/part-0.parquet")
    library = read_clip_library(mem_url)
    assert [r.name for r in library] == ["clip_0", "clip_0", "clip_1"]
    assert [f.rsplit("/", 1)[-1] for f in library.files()] == ["part-0.parquet", "part-1.parquet"]


def _write_table(path, **columns):
    pq.write_table(pa.table(columns), path)


def test_shard_rows_with_a_wrong_length_are_named_by_file_and_row(tmp_path, build):
    good = build.features(50).ravel()
    _write_table(tmp_path / "x.parquet", clip_id=[0, 1, 2], name=["ok", "short_list", "nan"], length=[50, 50, 50],
                 features=[good, good[:-263], np.where(np.arange(good.size) == 300, np.nan, good)])
    library = read_clip_library(tmp_path / "x.parquet")
    assert [r.name for r in library] == ["ok"]
    details = library.report.details()
    assert details[0] == (f"{tmp_path / 'x.parquet'}, row 1: length mismatch; field features of 'short_list'; "
                          f"expected length*263 = 13150 values; found 12887")
    assert details[1].startswith(f"{tmp_path / 'x.parquet'}, row 2: non-finite values")
    assert "first in frame 1" in details[1]
    with pytest.raises(InputError, match=r"x.parquet, row 1: length mismatch"):
        list(read_clip_library(tmp_path / "x.parquet", strict=True))


def test_shards_without_the_required_columns_or_not_parquet_at_all_are_refused(tmp_path, build):
    (tmp_path / "a").mkdir()
    _write_table(tmp_path / "a" / "cols.parquet", name=["x"], features=[build.features(50).ravel()])
    (tmp_path / "a" / "junk.parquet").write_bytes(b"definitely not parquet")
    library = read_clip_library(tmp_path / "a")
    assert list(library) == []
    details = library.report.details()
    assert details[0] == f"{tmp_path / 'a' / 'cols.parquet'}: missing columns; expected clip_id, name, length " \
                         "and one of joints, features; found no clip_id, length"
    assert details[1].startswith(f"{tmp_path / 'a' / 'junk.parquet'}: unreadable file; expected a Parquet file")


def test_shard_joints_must_match_the_length(tmp_path, build):
    _write_table(tmp_path / "j.parquet", clip_id=[0], name=["j"], length=[50],
                 features=[build.features(50).ravel()], joints=[np.zeros(49 * 66, np.float32)])
    library = read_clip_library(tmp_path / "j.parquet")
    assert list(library) == []
    assert "j.parquet, row 0: length mismatch; field joints of 'j'; expected length*66 = 3300 values" \
        in library.report.details()[0]


def test_the_writer_refuses_clips_it_could_not_read_back(tmp_path, build):
    bad = ClipRecord("nan", build.features(50), None, "t")
    bad.features[3, 3] = np.nan
    with pytest.raises(InputError, match=r"record 0 \('nan'\): non-finite values"):
        write_clip_shard([bad], tmp_path / "a.parquet")
    mismatch = ClipRecord("j", build.features(50), np.zeros((51, 22, 3)), "t")
    with pytest.raises(InputError, match=r"record 0 \('j'\): wrong shape; field joints; expected 50 frames"):
        write_clip_shard([mismatch], tmp_path / "b.parquet")
    assert not (tmp_path / "a.parquet").exists()


# ---- detection --------------------------------------------------------------------------------
def test_parquet_wins_over_npy_in_a_mixed_folder_and_says_so(tmp_path, build):
    write_clip_shard(_records(build, n=1), tmp_path / "s.parquet")
    np.save(tmp_path / "extra.npy", build.features(50))
    library = read_clip_library(tmp_path)
    assert library.kind == "parquet" and len(list(library)) == 1
    assert library.report.notes == ["1 .npy files beside the Parquet shards were not read"]
    assert read_clip_library(tmp_path, kind="npy").kind == "npy"


def test_nothing_to_read_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="no clips found; expected \\*.parquet or \\*.npy files"):
        read_clip_library(tmp_path)
    with pytest.raises(InputError, match="missing file"):
        read_clip_library(tmp_path / "absent")
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(InputError, match="unsupported clip file; .*found a .txt file"):
        read_clip_library(tmp_path / "notes.txt")
    with pytest.raises(InputError, match="unknown library kind"):
        read_clip_library(tmp_path, kind="bvh")
