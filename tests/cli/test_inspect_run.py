"""``hyperlora inspect`` / ``validate`` on a pipeline output (kind ``run``): summary, checks, exit codes."""
from __future__ import annotations

import json
import uuid

import fsspec
import numpy as np
import pytest
from typer.testing import CliRunner

from hyperlora_core.cli import _register, app
from hyperlora_core.cli.inspect import detect_kind
from hyperlora_core.shards.write import (build_errors_table, build_shard_table, errors_url, shard_url,
                                            write_table_atomic)
from schemas import METRIC_COLUMNS

_register()
runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _row(i: int) -> dict:
    rng = np.random.default_rng(i)
    styled = i % 2 == 0
    row = {"clip_id": i, "name": f"clip_{i}", "job": "augment", "prompt_id": f"p{i}", "prompt": "a person waves",
           "style_id": "ref_0" if styled else None, "style_label": "Zombie" if styled else None, "variant": 0,
           "seed": i, "length": 8, "fps": 20.0,
           "style_embedding": rng.normal(size=64).astype(np.float32) if styled else None,
           "generated_style_embedding": rng.normal(size=64).astype(np.float32),
           "joints": rng.normal(size=(8, 22, 3)).astype(np.float32), "sampler": "{}", "model_hash": "h"}
    row.update({m: float(rng.uniform()) for m in METRIC_COLUMNS})
    row["style_similarity"] = row["style_similarity"] if styled else None
    return row


def _output(out: str, shards: int = 2, per_shard: int = 3, errors: int = 1) -> str:
    for k in range(shards):
        write_table_atomic(build_shard_table([_row(k * per_shard + j) for j in range(per_shard)]), shard_url(out, k))
    failed = [{"clip_id": 100 + j, "name": f"clip_{100 + j}", "job": "augment", "prompt_id": "p", "variant": 0,
               "seed": 0, "stage": "decode", "error": "decoder produced NaN"} for j in range(errors)]
    if failed:
        write_table_atomic(build_errors_table(failed), errors_url(out, 0))
    with fsspec.open(f"{out}/plan.json", "w") as f:
        json.dump({"planned": shards * per_shard + errors, "shards": shards}, f)
    return out


@pytest.mark.parametrize("marker", ["shards", "plan.json", "manifest.json"])
def test_a_pipeline_output_is_detected_as_a_run(tmp_path, marker):
    if marker == "shards":
        (tmp_path / marker).mkdir()
    else:
        (tmp_path / marker).write_text("{}")
    assert detect_kind(str(tmp_path)) == "run"


def test_inspect_prints_counts_schema_and_metric_summaries(tmp_path):
    out = _output(str(tmp_path / "run"))
    result = _run("inspect", out)
    assert result.exit_code == 0, result.output
    assert f"{out}: reading as run" in result.output
    assert "shards: 2  rows: 6  error files: 1  error rows: 1  schema: v3" in result.output
    assert "plan: 7 clips in 2 shards" in result.output
    assert "styles: Zombie 3, (none) 3" in result.output
    assert "frames: mean 8  min 8  max 8" in result.output
    for m in METRIC_COLUMNS:
        assert f"  {m}" in result.output
    assert "errors by stage: decode 1" in result.output and "decode: clip_100: decoder produced NaN" in result.output


def test_validate_succeeds_on_a_complete_output_and_fails_on_a_missing_shard(tmp_path):
    out = _output(str(tmp_path / "run"))
    good = _run("validate", out)
    assert good.exit_code == 0, good.output
    assert "2 shards, 6 rows, 1 error rows (1 error files) of 7 planned in 2 shards: ok" in good.output
    (tmp_path / "run" / "shards" / "shard-000001.parquet").unlink()
    bad = _run("validate", out)
    assert bad.exit_code == 1
    assert "missing shards" in bad.output and "shard-000001.parquet" in bad.output
    assert "count mismatch" in bad.output


def test_validate_fails_on_a_corrupt_shard(tmp_path):
    out = _output(str(tmp_path / "run"))
    (tmp_path / "run" / "shards" / "shard-000000.parquet").write_bytes(b"PAR1 garbage")
    result = _run("validate", out)
    assert result.exit_code == 1
    assert f"{out}/shards/shard-000000.parquet: unreadable file" in result.output


def test_kind_run_reads_an_output_on_a_url():
    url = f"memory://cli-run-{uuid.uuid4().hex}"
    try:
        _output(url, shards=1, per_shard=2, errors=0)
        validated = _run("validate", url, "--kind", "run")
        inspected = _run("inspect", url, "--kind", "run")
    finally:
        fs, path = fsspec.core.url_to_fs(url)
        fs.rm(path, recursive=True)
    assert validated.exit_code == 0, validated.output
    assert "1 shards, 2 rows, 0 error rows" in validated.output
    assert inspected.exit_code == 0 and "rows: 2" in inspected.output


def test_inspect_of_a_folder_that_is_no_output_fails(tmp_path):
    result = _run("inspect", tmp_path / "absent", "--kind", "run")
    assert result.exit_code == 1
    assert "no pipeline output" in result.output
    assert _run("validate", tmp_path / "absent", "--kind", "run").exit_code == 1


def test_inspect_lists_the_inputs_a_run_skipped(tmp_path):
    out = _output(str(tmp_path / "run"), shards=1, per_shard=2, errors=0)
    skipped = [f"styles/bad{i}.npy: not finite; expected finite features; found NaN at frame 3" for i in range(3)]
    with fsspec.open(f"{out}/plan.json", "w") as f:
        json.dump({"planned": 2, "shards": 1, "skipped_inputs": skipped}, f)
    result = _run("inspect", out, "--problems", "2")
    assert result.exit_code == 0, result.output
    assert "skipped inputs: 3 (--skip-bad-inputs; not planned, so not in the errors table)" in result.output
    assert skipped[0] in result.output and skipped[1] in result.output and skipped[2] not in result.output
    assert "... and 1 more" in result.output
