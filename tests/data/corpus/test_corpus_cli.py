"""``hyperlora corpus`` writes the corpus, prints a summary and can draw example clips."""
from __future__ import annotations

import json

from typer.testing import CliRunner

from hyperlora_core.cli import _register, app

_register()
runner = CliRunner()


def test_corpus_command_writes_summarises_and_renders(tmp_path):
    out = tmp_path / "corpus"
    result = runner.invoke(app, ["corpus", "--out", str(out), "--clips", "6", "--style-clips", "4", "--seed", "2",
                                 "--render", "2"])
    assert result.exit_code == 0, result.output
    assert "6 content clips" in result.output and "4 style clips" in result.output
    assert len(list((out / "humanml3d" / "new_joint_vecs").glob("*.npy"))) >= 6
    renders = sorted(p.name for p in (out / "renders").glob("*.png"))
    assert len(renders) == 4 and renders[0].startswith("100style_") and renders[-1].startswith("humanml3d_")
    assert json.loads((out / "corpus.json").read_text())["seed"] == 2


def test_corpus_command_prints_json_on_request(tmp_path):
    result = runner.invoke(app, ["corpus", "--out", str(tmp_path / "c"), "--clips", "2", "--style-clips", "0",
                                 "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["n_clips"] == 2 and summary["n_style_clips"] == 0


def test_corpus_command_rejects_a_negative_seed(tmp_path):
    result = runner.invoke(app, ["corpus", "--out", str(tmp_path / "c"), "--seed", "-1"])
    assert result.exit_code != 0


def test_corpus_command_leaves_a_complete_corpus_and_refuses_other_arguments(tmp_path):
    out = tmp_path / "c"
    args = ["corpus", "--out", str(out), "--clips", "3", "--style-clips", "1"]
    assert runner.invoke(app, args).exit_code == 0
    before = (out / "humanml3d" / "Mean.npy").stat().st_mtime_ns
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert "already holds this corpus" in again.output and "left as it is" in again.output
    assert (out / "humanml3d" / "Mean.npy").stat().st_mtime_ns == before
    other = runner.invoke(app, ["corpus", "--out", str(out), "--clips", "4", "--style-clips", "1"])
    assert other.exit_code == 2 and "holds a complete corpus of other arguments" in other.output
