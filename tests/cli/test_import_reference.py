"""``hyperlora import-reference`` turns the reference's released files into a bundle that jobs load.

Run on the reference-layout fixtures of ``tests/fixtures/reference/`` (small sizes, seeded random
weights; README there), laid out as the reference repository names them."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hyperlora_core.models import ModelBundle
from hyperlora_core.models.config import (DenoiserConfig, HyperLoRAConfig, ModelConfig, StyleEncoderConfig,
                                          TextEncoderConfig, VAEConfig)

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "reference"
HYPERLORA = str(Path(sys.executable).parent / "hyperlora")
SMALL = ModelConfig(
    vae=VAEConfig(latent_dim=32),
    denoiser=DenoiserConfig(latent_dim=32, width=32, n_heads=4, ff_dim=64, n_layers=3, activation="gelu", text_dim=512),
    style_encoder=StyleEncoderConfig(latent_dim=32, hidden_dim=16, style_dim=16, num_layers=4),
    hyperlora=HyperLoRAConfig(style_dim=16, hidden_dim=32, rank=2, scale=1.0),
    text_encoder=TextEncoderConfig(kind="clip", dim=512, max_tokens=77),
)


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    return subprocess.run([HYPERLORA, "import-reference", *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.fixture()
def reference_root(tmp_path) -> Path:
    """The fixtures under the reference repository's paths, plus a Mean/Std pair."""
    root = tmp_path / "style-salad"
    layout = {
        "vae_net_best_fid.tar": "checkpoints/t2m/t2m_vae_gelu/model/net_best_fid.tar",
        "denoiser_net_best_fid.tar": "checkpoints/t2m/t2m_denoiser_vpred_vaegelu/model/net_best_fid.tar",
        "hyperlora_adapter.ckpt": "checkpoints/t2sm/ours/epoch_0100.ckpt",
    }
    for src, dst in layout.items():
        (root / dst).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(FIXTURES / src, root / dst)
    meta = root / "checkpoints/t2m/Comp_v6_KLD005/meta"
    meta.mkdir(parents=True)
    rng = np.random.default_rng(0)
    np.save(meta / "mean.npy", rng.normal(size=263).astype(np.float32))
    np.save(meta / "std.npy", rng.uniform(0.5, 2.0, size=263).astype(np.float32))
    (tmp_path / "small.json").write_text(SMALL.to_json())
    return root


def test_the_bundle_holds_the_reference_weights_and_statistics(reference_root, tmp_path):
    clip_dir = tmp_path / "clip"
    done = _run("--reference", str(reference_root), "--model-config", str(tmp_path / "small.json"),
                "--clip", str(clip_dir), "--out", str(tmp_path / "bundle"))
    assert done.returncode == 0, done.stderr
    assert "content_hash" in done.stdout
    bundle = ModelBundle.load(tmp_path / "bundle")
    cfg = json.loads((tmp_path / "bundle" / "config.json").read_text())["config"]
    assert cfg["text_encoder"] == {**SMALL.text_encoder.to_dict(), "path": str(clip_dir.resolve())}
    assert cfg["diffusion"]["zero_terminal_snr"] is False  # SALAD's schedule, not the embedded one
    meta = reference_root / "checkpoints/t2m/Comp_v6_KLD005/meta"
    assert np.array_equal(bundle.mean.numpy(), np.load(meta / "mean.npy"))
    assert np.array_equal(bundle.std.numpy(), np.load(meta / "std.npy"))
    f = load_file(FIXTURES / "vae.safetensors")  # the reference VAE's own decode of z
    with torch.no_grad():
        decoded = bundle.vae.decode(f["z"])
    assert float((decoded - f["decoded"]).abs().max() / f["decoded"].abs().max()) < 1e-4


def test_a_missing_file_is_named_with_its_role_and_nothing_is_written(reference_root, tmp_path):
    (reference_root / "checkpoints/t2sm/ours/epoch_0100.ckpt").unlink()
    done = _run("--reference", str(reference_root), "--model-config", str(tmp_path / "small.json"),
                "--out", str(tmp_path / "bundle"))
    assert done.returncode == 1
    assert "epoch_0100.ckpt" in done.stderr and "adapter" in done.stderr and "missing" in done.stderr
    assert not (tmp_path / "bundle").exists()


def test_wrong_sizes_and_bad_statistics_are_refused_naming_the_file(reference_root, tmp_path):
    done = _run("--reference", str(reference_root), "--out", str(tmp_path / "b1"))  # paper sizes vs small weights
    assert done.returncode == 1 and "net_best_fid.tar" in done.stderr and "shape" in done.stderr.lower()
    bad_std = tmp_path / "std.npy"
    np.save(bad_std, np.zeros(263, dtype=np.float32))
    done = _run("--reference", str(reference_root), "--model-config", str(tmp_path / "small.json"),
                "--std", str(bad_std), "--out", str(tmp_path / "b2"))
    assert done.returncode == 1 and str(bad_std) in done.stderr and "> 0" in done.stderr
    assert not (tmp_path / "b1").exists() and not (tmp_path / "b2").exists()


def test_without_a_reference_root_every_file_is_required(tmp_path):
    done = _run("--vae", "a.tar", "--out", str(tmp_path / "b"))
    assert done.returncode == 2 and "--denoiser" in done.stderr
