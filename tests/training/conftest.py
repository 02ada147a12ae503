"""Shared pieces of the training tests: a tiny model config, a loop of a few steps, the tiny corpus's data sets
and a bundle made from them."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import (DenoiserConfig, HyperLoRAConfig, ModelConfig, StyleEncoderConfig,
                                          TextEncoderConfig, VAEConfig)
from hyperlora_core.training.data import ContentSet, StyleSet
from hyperlora_core.training.loop import LoopConfig

TINY = ModelConfig(
    vae=VAEConfig(latent_dim=8, dropout=0.0),
    denoiser=DenoiserConfig(latent_dim=8, width=16, n_heads=2, ff_dim=32, n_layers=1, dropout=0.0, text_dim=384),
    style_encoder=StyleEncoderConfig(latent_dim=8, hidden_dim=16, style_dim=16),
    hyperlora=HyperLoRAConfig(style_dim=16, hidden_dim=32),
    text_encoder=TextEncoderConfig(kind="minilm", max_tokens=16, dim=384),
)


def loop_config(steps, lr=1e-3):
    return LoopConfig(steps=steps, lr=lr, log_every=max(1, steps // 3), save_every=steps)


@pytest.fixture(scope="module")
def data(tiny_corpus):
    content = ContentSet(tiny_corpus / "humanml3d")
    return content, StyleSet(tiny_corpus / "100style", content.mean, content.std)


@pytest.fixture(scope="module")
def bundle(data):
    content, _ = data
    return ModelBundle.create(TINY, seed=0, mean=torch.from_numpy(content.mean), std=torch.from_numpy(content.std))


def snapshot(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}
