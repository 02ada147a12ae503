"""``python jobs/train.py`` end to end at a tiny scale: trains, resumes, saves a bundle, reports."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hyperlora_core.models.bundle import ModelBundle

REPO = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.slow]


def _train(tmp_path: Path, corpus: Path, *extra: str, name: str = "") -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(REPO / "jobs" / "train.py"), "--corpus", str(corpus),
           "--runs", str(tmp_path / f"runs{name}"), "--out", str(tmp_path / f"bundle{name}"), "--scale", "0.002", *extra]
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


def test_train_job_trains_the_adapter_alone_on_a_bundles_backbone(tmp_path, tiny_corpus):
    first = _train(tmp_path, tiny_corpus)
    assert first.returncode == 0, first.stderr[-2000:]
    source = ModelBundle.load(tmp_path / "bundle")
    done = _train(tmp_path, tiny_corpus, "--backbone-from", str(tmp_path / "bundle"), name="-adapter")
    assert done.returncode == 0, done.stderr[-2000:]
    assert "[vae] step" not in done.stdout and "[denoiser] step" not in done.stdout and "[adapter] step" in done.stdout
    report = json.loads((tmp_path / "bundle-adapter" / "training_report.json").read_text())
    assert report["backbone_from"] == source.content_hash()
    trained = ModelBundle.load(tmp_path / "bundle-adapter")
    assert all(torch.equal(v, source.denoiser.state_dict()[k]) for k, v in trained.denoiser.state_dict().items())
    both = _train(tmp_path, tiny_corpus, "--backbone-from", str(tmp_path / "bundle"), "--vae-from",
                  str(tmp_path / "bundle"), name="-both")
    assert both.returncode == 2 and "--vae-from and --backbone-from: give one" in both.stderr
