"""``python jobs/train.py`` end to end at a tiny scale: trains, resumes, saves a bundle, reports."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hyperlora_core.models.bundle import ModelBundle

REPO = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.slow]


def _train(tmp_path: Path, corpus: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(REPO / "jobs" / "train.py"), "--corpus", str(corpus), "--runs", str(tmp_path / "runs"),
           "--out", str(tmp_path / "bundle"), "--scale", "0.002"]
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)


def test_train_job_writes_a_bundle_and_a_report(tmp_path, tiny_corpus):
    done = _train(tmp_path, tiny_corpus)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "[vae] step" in done.stdout and "[adapter] step" in done.stdout
    report = json.loads((tmp_path / "bundle" / "training_report.json").read_text())
    assert report["content_hash"] == ModelBundle.load(tmp_path / "bundle").content_hash()
    assert report["vae_reconstruction"]["clips"] > 0 and report["vae_reconstruction"]["mpjpe_m"] > 0
    assert report["style_strip"]["rows"] == ["no style", "Crouched", "ArmsAboveHead", "Zombie", "LeanLeft", "WideLegs"]
    assert report["style_strip"]["columns"] == "reference | generated"
    assert (tmp_path / "bundle" / "style_strip.png").stat().st_size > 0

    again = _train(tmp_path, tiny_corpus)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("nothing to do") == 3
