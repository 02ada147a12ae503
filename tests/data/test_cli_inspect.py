"""``hyperlora validate`` / ``inspect``: detect the layout, read everything, print counts and problems."""
from __future__ import annotations

import uuid

import fsspec
import numpy as np
import pytest
from typer.testing import CliRunner

from hyperlora_core.cli import _register, app
from hyperlora_core.cli.inspect import detect_kind
from hyperlora_core.data import ClipRecord, write_clip_shard

_register()
runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_validate_real_100style_reports_the_missing_ids_and_succeeds(style_fixture):
    result = _run("validate", style_fixture)
    assert result.exit_code == 0, result.output
    assert "reading as 100style" in result.output
    assert "clips with files: 2  styles: 47" in result.output
    assert "missing: 7518 listed but without a file" in result.output


def test_strict_validate_fails_with_the_first_problem(style_fixture):
    result = _run("validate", style_fixture, "--strict")
    assert result.exit_code == 1
    assert "030001.npy: missing file" in result.output


def test_validate_humanml3d_lists_problems_and_strict_exits_1(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60, "000002": 60})
    np.save(root / "new_joint_vecs" / "000002.npy", np.zeros((60, 7)))
    result = _run("validate", root)
    assert result.exit_code == 0, result.output
    assert "reading as humanml3d" in result.output and "ids: 2  entries: 1" in result.output
    assert "skipped: 1 (wrong shape: 1)" in result.output
    assert "000002.npy: wrong shape" in result.output
    strict = _run("validate", root, "--strict")
    assert strict.exit_code == 1 and "000002.npy: wrong shape" in strict.output
    assert _run("validate", root, "--split", "train").exit_code == 1  # no train.txt here


def test_validate_humanml3d_without_mean_and_std_names_both_and_exits_1(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60}, stats=False)
    result = _run("validate", root, "--kind", "humanml3d")
    assert result.exit_code == 1, result.output
    for name in ("Mean.npy", "Std.npy"):
        assert (f"statistics: problem: {root / name}: bad normalisation statistics: missing file; "
                f"expected (263,) statistics beside new_joint_vecs/; found no file") in result.output
    assert "not usable for training or evaluation: 2 problem(s) with Mean.npy, Std.npy" in result.output
    assert "loaded: 1" in result.output  # the clips are still read and reported
    assert _run("validate", root).exit_code == 1  # the same when the layout is detected
    # inspect looks, it does not judge: a folder used only for its prompts needs no statistics.
    looked = _run("inspect", root)
    assert looked.exit_code == 0, looked.output
    assert f"statistics: problem: {root / 'Mean.npy'}" in looked.output and "not usable" not in looked.output
    strict = _run("validate", root, "--strict")
    assert strict.exit_code == 1 and "Mean.npy: bad normalisation statistics: missing file" in strict.output


@pytest.mark.parametrize("name, array, problem, found", [
    ("Mean.npy", np.zeros((2, 263), np.float32), "wrong shape", "found (2, 263)"),
    ("Mean.npy", np.full(263, np.inf, np.float32), "non-finite values", "found 263 values (e.g. index 0: inf)"),
    ("Std.npy", np.zeros(263, np.float32), "std must be > 0", "found 263 values <= 0 (e.g. index 0: 0)"),
    ("Std.npy", -np.ones(263), "std must be > 0", "found 263 values <= 0 (e.g. index 0: -1)"),
])
def test_validate_humanml3d_with_malformed_statistics_exits_1(tmp_path, build, name, array, problem, found):
    root = build.humanml3d(tmp_path, {"000001": 60})
    np.save(root / name, array)
    result = _run("validate", root)
    assert result.exit_code == 1, result.output
    assert f"{root / name}: bad normalisation statistics: {problem}; expected " in result.output
    assert found in result.output and f"problem(s) with {name}" in result.output
    assert _run("inspect", root).exit_code == 0


def test_validate_humanml3d_with_good_statistics_prints_them_and_succeeds(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60})
    result = _run("validate", root)
    assert result.exit_code == 0, result.output
    assert "statistics: Mean.npy/Std.npy (263,), std 2..2" in result.output and "problem" not in result.output


def test_inspect_lists_the_first_items(hml_fixture):
    result = _run("inspect", hml_fixture / "new_joints", "--items", "5")
    assert result.exit_code == 0, result.output
    assert "library: npy  files: 1  clips: 1" in result.output
    assert "012314  169 frames" in result.output


def test_validate_reads_parquet_shards_on_a_url(build):
    url = f"memory://cli-inspect-{uuid.uuid4().hex}"
    write_clip_shard([ClipRecord("c", build.features(48), None, "t")], f"{url}/s.parquet")
    try:
        result = _run("validate", url)
    finally:
        fs, path = fsspec.core.url_to_fs(url)
        fs.rm(path, recursive=True)
    assert result.exit_code == 0, result.output
    assert "library: parquet  files: 1  clips: 1" in result.output


def test_bad_kind_is_a_usage_error(tmp_path):
    result = _run("validate", tmp_path, "--kind", "bvh")
    assert result.exit_code == 2 and "bvh" in result.output


@pytest.mark.parametrize("layout, kind", [
    ({"new_joint_vecs": None, "texts": None}, "humanml3d"),
    ({"new_joint_vecs": None}, "clips"),
    ({"new_joint_vecs": None, "100STYLE_name_dict.txt": ""}, "100style"),
    ({"new_joint_vecs": None, "100style_smoodi.json": "{}"}, "100style"),
    ({"a.npy": ""}, "clips"),
])
def test_detect_kind(tmp_path, layout, kind):
    for name, content in layout.items():
        if content is None:
            (tmp_path / name).mkdir()
        else:
            (tmp_path / name).write_text(content)
    assert detect_kind(str(tmp_path)) == kind
    assert detect_kind("s3://bucket/shards") == "clips"
