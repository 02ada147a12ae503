"""Shared test fixtures: where the real reference data lives, and deterministic synthetic motion."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
# No per-example time limit: hypothesis's default 200 ms deadline failed test_mirror under mutation testing
# on this 2-core machine when another job held the cores (288 ms); what these tests check is values, not speed.
settings.register_profile("hyperlora", deadline=None)
settings.load_profile("hyperlora")

REPO = Path(__file__).resolve().parents[1]
# Beside the project; mutmut runs the tests from a copy at <repo>/mutants, one folder further down.
FIXTURES = next((p / "shared" / "fixtures" for p in REPO.parents[:2] if (p / "shared" / "fixtures").is_dir()),
                REPO.parent / "shared" / "fixtures")


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    """The real HumanML3D / 100STYLE files kept beside the project (never inside it)."""
    if not (FIXTURES / "humanml3d").is_dir():
        pytest.skip(f"real-data fixtures not found at {FIXTURES} (a user's clone has none); conformance test skipped")
    return FIXTURES


@pytest.fixture(scope="session")
def synthetic_joints():
    """A factory of smooth, plausible-ish random motions on the target skeleton (T, 22, 3)."""
    from hyperlora_core.motion import quaternion as Q
    from hyperlora_core.motion.features import forward_kinematics
    from hyperlora_core.motion.skeleton import TARGET_OFFSETS

    def make(seed: int, frames: int = 80) -> np.ndarray:
        rng = np.random.default_rng(seed)
        t = np.arange(frames)[:, None] / 20.0
        freq = rng.uniform(0.3, 1.5, size=(1, 22))
        phase = rng.uniform(0, 2 * np.pi, size=(1, 22))
        amp = rng.uniform(0.05, 0.5, size=(1, 22))
        angle = amp * np.sin(2 * np.pi * freq * t + phase)
        axis = rng.normal(size=(1, 22, 3)).repeat(frames, 0)
        quats = Q.qfrom_axis_angle(axis, angle)
        yaw = np.cumsum(rng.uniform(-0.03, 0.03) + 0.01 * np.sin(t[:, 0] * 2))
        quats[:, 0] = Q.qmul(Q.qyrot(yaw), quats[:, 0])
        root = np.zeros((frames, 3))
        root[:, 0] = np.cumsum(rng.normal(0.0, 0.01, frames)) + rng.uniform(-2, 2)
        root[:, 2] = np.cumsum(np.full(frames, rng.uniform(-0.05, 0.05)))
        root[:, 1] = 0.9 + 0.03 * np.sin(2 * np.pi * 2 * t[:, 0])
        return forward_kinematics(quats, root, TARGET_OFFSETS)

    return make


@pytest.fixture(scope="session")
def tiny_corpus(tmp_path_factory) -> Path:
    """A small embedded corpus (60 content clips, 2 style clips for each of the 27 styles), written once."""
    from hyperlora_core.data.corpus import STYLE_NAMES, write_corpus

    out = tmp_path_factory.mktemp("corpus")
    write_corpus(out, n_clips=60, n_style_clips=2 * len(STYLE_NAMES), seed=0, workers=1)
    return out


@pytest.fixture(scope="session")
def tiny_scorers(tmp_path_factory) -> Path:
    """A scorer directory (style classifier over the 27 corpus styles + text-motion evaluator) with
    untrained small models: what the scorer columns hold is then arbitrary but well defined."""
    import torch

    from hyperlora_core.data.corpus import STYLE_NAMES
    from hyperlora_core.judges.classifier import StyleClassifier, StyleClassifierConfig, TrainedStyleClassifier, \
        save_classifier
    from hyperlora_core.judges.evaluator import EvaluatorConfig, MotionTextScorer, TextMotionEvaluator
    from hyperlora_core.models.text import TextEncoderConfig, load_text_encoder

    out = tmp_path_factory.mktemp("scorers")
    torch.manual_seed(0)
    mean, std = np.zeros(263, np.float32), np.ones(263, np.float32)
    clf = StyleClassifier(StyleClassifierConfig.small(len(STYLE_NAMES)))
    save_classifier(TrainedStyleClassifier(clf.eval(), mean, std, list(STYLE_NAMES)), out)
    text_cfg = TextEncoderConfig()
    ev = TextMotionEvaluator(EvaluatorConfig(width=32, embed_dim=32, dropout=0.0))
    MotionTextScorer(ev, mean, std, load_text_encoder(text_cfg), text_config=text_cfg.to_dict()).save(out)
    return out


@pytest.fixture()
def reference_config():
    """The small sizes of the reference-layout fixtures (``tests/fixtures/reference``, seeded random weights)."""
    from hyperlora_core.models.config import (DenoiserConfig, HyperLoRAConfig, ModelConfig, StyleEncoderConfig,
                                              TextEncoderConfig, VAEConfig)

    return ModelConfig(
        vae=VAEConfig(latent_dim=32),
        denoiser=DenoiserConfig(latent_dim=32, width=32, n_heads=4, ff_dim=64, n_layers=3, activation="gelu",
                                text_dim=512),
        style_encoder=StyleEncoderConfig(latent_dim=32, hidden_dim=16, style_dim=16, num_layers=4),
        hyperlora=HyperLoRAConfig(style_dim=16, hidden_dim=32, rank=2, scale=1.0),
        text_encoder=TextEncoderConfig(kind="clip", dim=512, max_tokens=77),
    )


@pytest.fixture()
def reference_root(tmp_path) -> Path:
    """The reference-layout fixtures under the reference repository's paths, plus a float32 Mean/Std pair."""
    import shutil

    from hyperlora_core.models.reference_import import ReferenceFiles

    root = tmp_path / "style-salad"
    files = ReferenceFiles.under(root)
    for src, dst in (("vae_net_best_fid.tar", files.vae), ("denoiser_net_best_fid.tar", files.denoiser),
                     ("hyperlora_adapter.ckpt", files.adapter)):
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / "tests" / "fixtures" / "reference" / src, dst)
    files.mean.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    np.save(files.mean, rng.normal(size=263).astype(np.float32))
    np.save(files.std, rng.uniform(0.5, 2.0, size=263).astype(np.float32))
    return root


@pytest.fixture(scope="session")
def quick_fit() -> list[str]:
    """Flags for a job on the embedded default that tests the pipeline, not the fit: the default fits each reference
    by 300 Adam steps (about 30-70 s a reference on one thread here); 4 steps still run the whole fit path."""
    return ["--sampler.reference_fit_steps", "4"]
