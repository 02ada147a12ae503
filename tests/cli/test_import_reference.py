"""``hyperlora import-reference`` turns the reference's released files into a bundle that jobs load.

Run on the reference-layout fixtures of ``tests/fixtures/reference/`` (small sizes, seeded random
weights; README there), laid out as the reference repository names them (the ``reference_root`` fixture)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hyperlora_core.models import ModelBundle

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "reference"
HYPERLORA = str(Path(sys.executable).parent / "hyperlora")


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    return subprocess.run([HYPERLORA, "import-reference", *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.fixture()
def small_json(reference_config, tmp_path) -> Path:
    path = tmp_path / "small.json"
    path.write_text(reference_config.to_json())
    return path


def test_the_bundle_holds_the_reference_weights_and_statistics(reference_root, reference_config, small_json, tmp_path):
    clip_dir = tmp_path / "clip"
    done = _run("--reference", str(reference_root), "--model-config", str(small_json),
                "--clip", str(clip_dir), "--out", str(tmp_path / "bundle"))
    assert done.returncode == 0, done.stderr
    assert "content_hash" in done.stdout
    bundle = ModelBundle.load(tmp_path / "bundle")
    cfg = json.loads((tmp_path / "bundle" / "config.json").read_text())["config"]
    assert cfg["text_encoder"] == {**reference_config.text_encoder.to_dict(), "path": str(clip_dir.resolve())}
    assert cfg["diffusion"]["zero_terminal_snr"] is False  # SALAD's schedule, not the embedded one
    meta = reference_root / "checkpoints/t2m/Comp_v6_KLD005/meta"
    assert np.array_equal(bundle.mean.numpy(), np.load(meta / "mean.npy"))
    assert np.array_equal(bundle.std.numpy(), np.load(meta / "std.npy"))
    f = load_file(FIXTURES / "vae.safetensors")  # the reference VAE's own decode of z
    with torch.no_grad():
        decoded = bundle.vae.decode(f["z"])
    assert float((decoded - f["decoded"]).abs().max() / f["decoded"].abs().max()) < 1e-4


def test_a_missing_file_is_named_with_its_role_and_nothing_is_written(reference_root, small_json, tmp_path):
    (reference_root / "checkpoints/t2sm/ours/epoch_0100.ckpt").unlink()
    done = _run("--reference", str(reference_root), "--model-config", str(small_json),
                "--out", str(tmp_path / "bundle"))
    assert done.returncode == 1
    assert "epoch_0100.ckpt" in done.stderr and "adapter" in done.stderr and "missing" in done.stderr
    assert not (tmp_path / "bundle").exists()


def test_wrong_sizes_and_bad_statistics_are_refused_naming_the_file(reference_root, small_json, tmp_path):
    done = _run("--reference", str(reference_root), "--out", str(tmp_path / "b1"))  # paper sizes vs small weights
    assert done.returncode == 1 and "net_best_fid.tar" in done.stderr and "shape" in done.stderr.lower()
    bad_std = tmp_path / "std.npy"
    np.save(bad_std, np.zeros(263, dtype=np.float32))
    done = _run("--reference", str(reference_root), "--model-config", str(small_json),
                "--std", str(bad_std), "--out", str(tmp_path / "b2"))
    assert done.returncode == 1 and str(bad_std) in done.stderr and "> 0" in done.stderr
    assert not (tmp_path / "b1").exists() and not (tmp_path / "b2").exists()


def test_without_a_reference_root_every_file_is_required(tmp_path):
    done = _run("--vae", "a.tar", "--out", str(tmp_path / "b"))
    assert done.returncode == 2 and "--denoiser" in done.stderr
