"""Parity with the reference implementation (style-salad, with SALAD vendored), module by module.

The fixtures in ``tests/fixtures/reference/`` were produced by running the reference code itself at small
sizes with seeded random weights (see that folder's README.md: commit, sizes, seeds, what each file holds).
Here the reference's own checkpoint files go through OUR real-checkpoint loaders, our modules run on the
same inputs, and each output must equal the reference's to 1e-4 of the output's scale
(max |ours - ref| / max |ref|). No reference code is needed to run these tests.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from hyperlora_core.models.checkpoint import load_hyperlora_adapter, load_salad_checkpoint
from hyperlora_core.models.config import (DenoiserConfig, HyperLoRAConfig, ModelConfig, StyleEncoderConfig,
                                          TextEncoderConfig, VAEConfig)

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "reference"
TOL = 1e-4
LATENT_JOINTS = 7

# The sizes the fixtures were made at (README.md, "Sizes").
VAE_CFG = VAEConfig(latent_dim=32)
DEN_CFG = DenoiserConfig(latent_dim=32, width=32, n_heads=4, ff_dim=64, n_layers=3, activation="gelu",
                         text_dim=512)
MODEL_CFG = ModelConfig(
    vae=VAE_CFG, denoiser=DEN_CFG,
    style_encoder=StyleEncoderConfig(latent_dim=32, hidden_dim=16, style_dim=16, num_layers=4),
    hyperlora=HyperLoRAConfig(style_dim=16, hidden_dim=32, rank=2, scale=1.0),
    text_encoder=TextEncoderConfig(dim=512),
)


def relative_error(ours: torch.Tensor, ref: torch.Tensor) -> float:
    """max |ours - ref| / max |ref|."""
    assert ours.shape == ref.shape, (tuple(ours.shape), tuple(ref.shape))
    return float((ours.double() - ref.double()).abs().max() / ref.double().abs().max())


def assert_matches(ours: torch.Tensor, ref: torch.Tensor, what: str) -> None:
    err = relative_error(ours, ref)
    assert err < TOL, f"{what}: max relative difference {err:.3e} >= {TOL:.0e}"


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def vae():
    return load_salad_checkpoint(FIXTURES / "vae_net_best_fid.tar", "vae", VAE_CFG)


@pytest.fixture(scope="module")
def denoiser():
    return load_salad_checkpoint(FIXTURES / "denoiser_net_best_fid.tar", "denoiser", DEN_CFG)


@pytest.fixture(scope="module")
def adapter():
    """(style encoder f_θ, HyperLoRA f_ψ) from the reference's trained-parameter checkpoint."""
    return load_hyperlora_adapter(FIXTURES / "hyperlora_adapter.ckpt", MODEL_CFG)


@pytest.fixture(scope="module")
def prompts():
    """The fixed per-token text features that stood in for CLIP: (features [P, L, 512], mask [P, L])."""
    f = load_file(FIXTURES / "text_features.safetensors")
    n = sum(1 for k in f if k.startswith("feats."))
    return (torch.stack([f[f"feats.{i}"] for i in range(n)]),
            torch.stack([f[f"mask.{i}"] for i in range(n)]).bool())


# ---------------------------------------------------------------------------------------------- VAE

def test_vae_encoder_gives_the_reference_mean_and_logvar(vae):
    f = load_file(FIXTURES / "vae.safetensors")
    with torch.no_grad():
        mean, logvar = vae.encode(f["motion"])
    assert_matches(mean, f["mean"], "VAE mean")
    assert_matches(logvar, f["logvar"], "VAE logvar")


def test_vae_decoder_gives_the_reference_motion(vae):
    f = load_file(FIXTURES / "vae.safetensors")
    with torch.no_grad():
        assert_matches(vae.decode(f["z"]), f["decoded"], "VAE decode")


# ---------------------------------------------------------------------------------------------- denoiser

def _denoiser_case(prompts):
    f = load_file(FIXTURES / "denoiser.safetensors")
    feats, masks = prompts
    idx = f["prompt_index"].long()
    return f, feats[idx], masks[idx], f["len_mask"].bool()


def _real_frames(v: torch.Tensor, latent_mask: torch.Tensor) -> torch.Tensor:
    """Padded latent frames zeroed: only real frames are compared (the reference feeds padding through
    unmasked; ours zeroes it first -- neither lets it reach a real frame)."""
    return v * latent_mask[:, :, None, None]


def test_denoiser_matches_the_reference_without_style(denoiser, prompts):
    """Mixed lengths (6, 4, 5 latent frames), different timesteps and prompts per row, no style."""
    f, text, text_mask, lm = _denoiser_case(prompts)
    with torch.no_grad():
        v = denoiser(f["x"], f["t"].long(), text, text_mask, lm)
    assert_matches(_real_frames(v, lm), _real_frames(f["v_plain"], lm), "denoiser without style")


def test_denoiser_matches_the_reference_with_style_on_every_row(denoiser, adapter, prompts):
    _, hyperlora = adapter
    f, text, text_mask, lm = _denoiser_case(prompts)
    t = f["t"].long()
    with torch.no_grad():
        film = hyperlora.stylized_film(f["style"], t, denoiser)
        v = denoiser(f["x"], t, text, text_mask, lm, film=film)
    assert_matches(_real_frames(v, lm), _real_frames(f["v_style"], lm), "denoiser with style")
    # the fixture is informative: the style moves the output by far more than the tolerance
    assert relative_error(_real_frames(f["v_plain"], lm), _real_frames(f["v_style"], lm)) > 100 * TOL


def test_denoiser_matches_the_reference_on_a_batch_with_a_mixed_style_mask(denoiser, adapter, prompts):
    """Rows whose style_mask is False get the frozen FiLM (the reference zeroes their LoRA delta)."""
    _, hyperlora = adapter
    f, text, text_mask, lm = _denoiser_case(prompts)
    t = f["t"].long()
    styled = f["style_mask"].bool()
    with torch.no_grad():
        film = torch.where(styled[:, None, None], hyperlora.stylized_film(f["style"], t, denoiser),
                           denoiser.base_film(t))
        v = denoiser(f["x"], t, text, text_mask, lm, film=film)
    assert_matches(_real_frames(v, lm), _real_frames(f["v_mixed"], lm), "denoiser with a mixed style mask")


# ---------------------------------------------------------------------------------------------- style encoder

def test_style_encoder_matches_the_reference_style_mlp_and_its_normalised_embedding(adapter):
    """The reference's StyleMLP divides the token sum by the number of real frames (not frames x joints),
    so its raw output is 7x our masked token mean; after the L2 normalisation its caller applies, the two
    embeddings are the same."""
    style_encoder, _ = adapter
    f = load_file(FIXTURES / "style_encoder.safetensors")
    mask = f["mask"].bool()
    with torch.no_grad():
        assert_matches(style_encoder.pooled(f["z"], mask) * LATENT_JOINTS, f["raw"], "StyleMLP raw output")
        assert_matches(style_encoder(f["z"], mask), f["embedding"], "normalised style embedding")


# ---------------------------------------------------------------------------------------------- HyperLoRA

def test_hyperlora_gives_the_reference_low_rank_factors_for_every_film_generator(denoiser, adapter):
    """Generator f of our table is the reference's LoRA at module path ``denoiser.film_names()[f]``;
    A(s) [N, rank, W] and B(s) [N, 2W, rank] equal the reference's per generator."""
    _, hyperlora = adapter
    f = load_file(FIXTURES / "hyperlora_factors.safetensors")
    names = denoiser.film_names()
    assert sorted(f"A.{n}" for n in names) == sorted(k for k in f if k.startswith("A."))
    with torch.no_grad():
        a, b = hyperlora.factors(f["style"])
    for i, name in enumerate(names):
        assert_matches(a[:, i], f[f"A.{name}"], f"A of {name}")
        assert_matches(b[:, i], f[f"B.{name}"], f"B of {name}")
