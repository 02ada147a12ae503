"""``hyperlora augment`` / ``hyperlora transfer`` run the jobs of ``jobs/`` with their flags, on a local Ray."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hyperlora_core.shards.check import validate_output
from hyperlora_core.shards.read import read_output

HYPERLORA = str(Path(sys.executable).parent / "hyperlora")


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", HF_HUB_OFFLINE="1")
    env.pop("RAY_ADDRESS", None)
    return subprocess.run([HYPERLORA, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.ray
@pytest.mark.slow
def test_hyperlora_transfer_restyles_clips_on_a_local_ray(tmp_path, tiny_corpus):
    done = _run("transfer", "--out", "restyled", "--corpus", str(tiny_corpus), "--sources", "2", "--styles", "2",
                "--steps", "3", "--shard-size", "3", cwd=tmp_path)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    out = tmp_path / "restyled"  # a relative --out is resolved against the caller's directory
    assert f"output: {out}" in done.stdout
    report = validate_output(str(out))
    assert report.ok and report.rows == 4, report.summary()
    arrays = read_output(str(out))
    assert set(arrays.source_ids) == {s for s in arrays.source_ids if s} and len(set(arrays.source_ids)) == 2
    assert set(arrays.jobs) == {"transfer"}
    inspect = _run("inspect", str(out), cwd=tmp_path)
    assert inspect.returncode == 0 and "foot_skating_ratio" in inspect.stdout


def test_bad_input_is_one_clear_message_before_any_work(tmp_path):
    done = _run("augment", "--out", str(tmp_path / "x"), "--style-source", str(tmp_path / "missing"), cwd=tmp_path)
    assert done.returncode == 2 and "missing" in done.stderr and "ray" not in done.stdout.lower()
    assert not (tmp_path / "x" / "shards").exists()
    bad_key = tmp_path / "bad.yaml"
    bad_key.write_text("out: somewhere\nvariantz: 3\n")
    done = _run("augment", "--config", str(bad_key), cwd=tmp_path)
    assert done.returncode == 2 and "variantz" in done.stderr and str(bad_key) in done.stderr
    done = _run("augment", "--out", "memory://shards", "--prompts", "1", "--styles", "1", cwd=tmp_path)
    assert done.returncode == 2 and "memory://" in done.stderr
