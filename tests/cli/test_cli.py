"""The hyperlora command: help lists the commands; render draws a clip file."""
from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from hyperlora_core.cli import _register, app
from hyperlora_core.motion import joints_to_features

_register()
runner = CliRunner()


def test_help_lists_commands():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "render" in result.output


def test_render_accepts_features_and_joints(synthetic_joints, tmp_path):
    joints = synthetic_joints(0)
    np.save(tmp_path / "j.npy", joints.astype(np.float32))
    np.save(tmp_path / "f.npy", joints_to_features(joints))
    for name in ("j", "f"):
        result = runner.invoke(app, ["render", str(tmp_path / f"{name}.npy"), "--gif", str(tmp_path / f"{name}.gif")])
        assert result.exit_code == 0, result.output
        assert (tmp_path / f"{name}.png").stat().st_size > 0
        assert (tmp_path / f"{name}.gif").stat().st_size > 0


def test_render_body_view_draws_each_pose_from_the_front_and_the_side(synthetic_joints, tmp_path):
    from PIL import Image

    np.save(tmp_path / "j.npy", synthetic_joints(0).astype(np.float32))
    result = runner.invoke(app, ["render", str(tmp_path / "j.npy"), "--view", "body", "--frames", "3",
                                 "--out", str(tmp_path / "b.png")])
    assert result.exit_code == 0, result.output
    with Image.open(tmp_path / "b.png") as img:
        assert img.size == (3 * 2 * 96, 160)  # 3 poses, two views each, 0.6 x 160 px a view
    bad = runner.invoke(app, ["render", str(tmp_path / "j.npy"), "--view", "top"])
    assert bad.exit_code == 2 and "--view: expected one of oblique, body, found 'top'" in bad.output


def test_render_names_the_file_and_shape_it_cannot_draw(tmp_path):
    np.save(tmp_path / "bad.npy", np.zeros((5, 7)))
    result = runner.invoke(app, ["render", str(tmp_path / "bad.npy")])
    assert result.exit_code != 0
    assert "bad.npy" in result.output and "(5, 7)" in result.output


def test_render_refuses_empty_pickled_and_non_finite_clips_and_draws_nothing(synthetic_joints, tmp_path):
    (tmp_path / "empty.npy").write_bytes(b"")
    np.save(tmp_path / "pickled.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    nan = synthetic_joints(1).astype(np.float32)
    nan[3, 4, 1] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    for name, problem in (("empty", "unreadable file"), ("pickled", "unreadable file"), ("nan", "non-finite values")):
        result = runner.invoke(app, ["render", str(tmp_path / f"{name}.npy")])
        assert result.exit_code == 2, (name, result.output)
        assert f"{name}.npy" in result.output and problem in result.output, result.output
        assert not (tmp_path / f"{name}.png").exists() and "Traceback" not in result.output


def test_generate_draws_a_prompt_under_styles_with_the_shipped_weights(tiny_corpus, tmp_path):
    result = runner.invoke(app, ["generate", "--corpus", str(tiny_corpus), "--out", str(tmp_path), "--steps", "2",
                                 "--frames", "40", "--style", "Zombie"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "0_Zombie.png").is_file() and (tmp_path / "0_no_style.png").is_file()
    assert np.load(tmp_path / "0_Zombie.joints.npy").shape == (40, 22, 3)
    assert "style cosine" in result.output


def test_generate_names_an_unknown_style(tiny_corpus, tmp_path):
    result = runner.invoke(app, ["generate", "--corpus", str(tiny_corpus), "--out", str(tmp_path), "--style", "Moonwalk"])
    assert result.exit_code != 0
    assert "Moonwalk" in result.output


def test_validate_of_a_humanml3d_folder_reports_missing_statistics(tiny_corpus, tmp_path):
    import shutil

    hml = tmp_path / "humanml3d"
    shutil.copytree(tiny_corpus / "humanml3d", hml)
    ok = runner.invoke(app, ["validate", str(hml), "--kind", "humanml3d", "--split", "test"])
    assert ok.exit_code == 0 and "statistics: Mean.npy/Std.npy (263,)" in ok.output
    (hml / "Std.npy").unlink()
    lax = runner.invoke(app, ["validate", str(hml), "--kind", "humanml3d", "--split", "test"])
    assert lax.exit_code == 1 and "statistics: problem" in lax.output and "Std.npy" in lax.output
    looked = runner.invoke(app, ["inspect", str(hml), "--kind", "humanml3d", "--split", "test"])
    assert looked.exit_code == 0 and "statistics: problem" in looked.output
    strict = runner.invoke(app, ["validate", str(hml), "--kind", "humanml3d", "--split", "test", "--strict"])
    assert strict.exit_code == 1 and "Std.npy" in strict.output


def test_corpus_into_a_file_is_one_clear_line_not_a_traceback(tmp_path):
    (tmp_path / "afile").write_text("x")
    result = runner.invoke(app, ["corpus", "--out", str(tmp_path / "afile"), "--clips", "2", "--style-clips", "0"])
    assert result.exit_code == 2
    assert f"{tmp_path / 'afile'}: output not writable" in result.output and "Traceback" not in result.output
