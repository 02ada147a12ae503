"""Previews pick the rows asked for and put each clip beside its reference and its same-seed unstylized twin."""
from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hyperlora_core.cli import _register, app
from hyperlora_core.errors import InputError
from hyperlora_core.motion import features_to_joints, joints_to_features
from hyperlora_core.pipeline.previews import comparisons, select_rows
from hyperlora_core.shards import build_shard_table, read_output, shard_url, write_table_atomic
from schemas.clip_shard import METRIC_COLUMNS

_register()


def _row(i: int, joints: np.ndarray, style: tuple[str, str] | None, prompt: str, variant: int, seed: int) -> dict:
    row = {"clip_id": 1000 + i, "name": f"clip_{i}", "job": "augment", "prompt_id": prompt, "prompt": "a person walks",
           "style_id": style[0] if style else None, "style_label": style[1] if style else None, "variant": variant,
           "seed": seed, "length": len(joints), "fps": 20.0,
           "style_embedding": np.ones(8, np.float32) if style else None,
           "generated_style_embedding": np.ones(8, np.float32), "joints": joints.astype(np.float32),
           "sampler": "{}", "model_hash": "h"}
    row.update({m: 0.5 for m in METRIC_COLUMNS})
    row["style_similarity"] = 0.5 if style else None
    return row


@pytest.fixture()
def run(tmp_path, synthetic_joints):
    """A two-style run with unstylized twins, whose manifest points at a folder of reference clips."""
    refs = tmp_path / "refs"
    refs.mkdir()
    for k in range(2):
        np.save(refs / f"ref_{k}.npy", joints_to_features(synthetic_joints(10 + k, frames=60)))
    out = tmp_path / "run"
    rows = [_row(0, synthetic_joints(0), ("ref_0", "Zombie"), "p0", 0, 7),
            _row(1, synthetic_joints(1), ("ref_1", "Crouched"), "p0", 0, 7),
            _row(2, synthetic_joints(2), None, "p0", 0, 7),
            _row(3, synthetic_joints(3), ("ref_1", "Crouched"), "p1", 0, 9)]
    write_table_atomic(build_shard_table(rows), shard_url(str(out), 0))
    config = {"style_source": str(refs), "corpus": str(tmp_path / "corpus"), "include_unstylized": True}
    (out / "manifest.json").write_text(json.dumps({"job": "augment", "config": config}))
    return out, refs


def test_rows_are_chosen_by_clip_id_or_name_or_drawn_by_style(run):
    out, _ = run
    arrays = read_output(str(out))
    assert select_rows(arrays, "run", clip="1003") == [3]
    assert select_rows(arrays, "run", clip="clip_1") == [1]
    assert select_rows(arrays, "run", sample=10, style="Crouched") == [1, 3]
    assert select_rows(arrays, "run", sample=10) == [0, 1, 3], "a sample draws stylized rows"
    assert select_rows(arrays, "run", sample=2, seed=3) == select_rows(arrays, "run", sample=2, seed=3)


def test_bad_choices_name_what_was_expected(run):
    arrays = read_output(str(run[0]))
    with pytest.raises(InputError, match="exactly one of --clip ID and --sample N"):
        select_rows(arrays, "run")
    with pytest.raises(InputError, match="no such clip.*'nope'"):
        select_rows(arrays, "run", clip="nope")
    with pytest.raises(InputError, match="expected one of Crouched, Zombie; found 'Old'"):
        select_rows(arrays, "run", sample=1, style="Old")


def test_a_clip_is_shown_with_its_own_reference_and_its_same_seed_unstylized_twin(run):
    out, refs = run
    arrays = read_output(str(out))
    (c1, c3) = comparisons(str(out), arrays, [1, 3])
    assert [p.label for p in c1.panels] == ["generated (Crouched)", "reference (Crouched)", "unstylized, same seed"]
    np.testing.assert_array_equal(c1.panels[0].joints, arrays.joints[1])
    np.testing.assert_allclose(c1.panels[1].joints, features_to_joints(np.load(refs / "ref_1.npy")), atol=1e-6)
    np.testing.assert_array_equal(c1.panels[2].joints, arrays.joints[2])
    assert [p.label for p in c3.panels] == ["generated (Crouched)", "reference (Crouched)"], "p1 has no twin"
    assert c1.missing == [] and c3.missing == []


def test_a_reference_that_is_gone_is_reported_and_the_clip_still_drawn(run):
    out, refs = run
    (refs / "ref_0.npy").unlink()
    (c0,) = comparisons(str(out), read_output(str(out)), [0])
    assert [p.label for p in c0.panels] == ["generated (Zombie)", "unstylized, same seed"]
    assert c0.missing == [f"reference: reference 'ref_0' is no longer in {str(refs)!r}"]


def test_render_of_a_run_writes_a_trail_and_an_animation_per_clip(run, tmp_path):
    out, _ = run
    result = CliRunner().invoke(app, ["render", str(out), "--sample", "2", "--style", "Crouched",
                                      "--out", str(tmp_path / "pics")])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "pics").iterdir()) == ["clip_1.gif", "clip_1.png", "clip_3.gif",
                                                                     "clip_3.png"]
    assert "(generated (Crouched), reference (Crouched), unstylized, same seed)" in result.output


def test_render_of_a_run_names_a_clip_it_cannot_find_and_writes_nothing(run, tmp_path):
    out, _ = run
    result = CliRunner().invoke(app, ["render", str(out), "--clip", "42", "--out", str(tmp_path / "pics")])
    assert result.exit_code == 1
    assert "no such clip" in result.output and "'42'" in result.output
    assert not (tmp_path / "pics").exists()
