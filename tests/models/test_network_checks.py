"""The networks at their edges: dropout acts only while training, masks of any dtype read as bool,
padding never reaches a pooled frame, odd sinusoid widths get their zero column, and the shape
refusals print the shape they were given."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.models.attention import MultiheadAttention
from hyperlora_core.models.config import DenoiserConfig, VAEConfig
from hyperlora_core.models.denoiser import Denoiser
from hyperlora_core.models.layers import TimestepEmbedding
from hyperlora_core.models.skeleton_conv import STPool
from hyperlora_core.models.vae import STVAE


def _attention_inputs():
    g = torch.Generator().manual_seed(0)
    return torch.randn(2, 5, 16, generator=g)


def test_attention_dropout_acts_while_training_and_never_in_eval():
    torch.manual_seed(0)
    attn = MultiheadAttention(16, 2, dropout=0.5)
    x = _attention_inputs()
    attn.eval()
    plain = attn(x, x, x)
    assert torch.equal(plain, attn(x, x, x))
    attn.train()
    torch.manual_seed(1)
    first = attn(x, x, x)
    torch.manual_seed(2)
    second = attn(x, x, x)
    assert not torch.allclose(first, second) and not torch.allclose(first, plain)
    no_dropout = MultiheadAttention(16, 2, dropout=0.0)
    no_dropout.load_state_dict(attn.state_dict())
    no_dropout.train()
    assert torch.allclose(no_dropout(x, x, x), plain, atol=1e-6)


def _denoiser_inputs(den: Denoiser, b: int = 2, t: int = 4, length: int = 3):
    g = torch.Generator().manual_seed(1)
    z = torch.randn(b, t, den.cfg.num_joints, den.cfg.latent_dim, generator=g)
    text = torch.randn(b, length, den.cfg.text_dim, generator=g)
    return z, torch.tensor([10, 500]), text


def test_an_integer_text_mask_reads_as_the_bool_mask():
    torch.manual_seed(0)
    den = Denoiser(DenoiserConfig(latent_dim=8, width=32, n_heads=4, ff_dim=64, text_dim=24)).eval()
    z, t, text = _denoiser_inputs(den)
    as_bool = torch.tensor([[True, True, False], [True, False, False]])
    with torch.no_grad():
        expected = den(z, t, text, as_bool)
        assert torch.allclose(den(z, t, text, as_bool.long()), expected, atol=1e-6)


def test_the_denoiser_names_the_z_and_latent_mask_shapes_it_was_given():
    torch.manual_seed(0)
    den = Denoiser(DenoiserConfig(latent_dim=8, width=32, n_heads=4, ff_dim=64, text_dim=24)).eval()
    z, t, text = _denoiser_inputs(den)
    mask = torch.ones(2, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"^Denoiser: expected z \[B, T', 7, 8\], got \(2, 4, 7, 9\)$"):
        den(torch.zeros(2, 4, 7, 9), t, text, mask)
    with pytest.raises(ValueError, match=r"^Denoiser: expected latent_mask \[2, 4\], got \(2, 3\)$"):
        den(z, t, text, mask, latent_mask=torch.ones(2, 3, dtype=torch.bool))


def test_the_vae_names_the_mask_shape_it_was_given():
    torch.manual_seed(0)
    vae = STVAE(VAEConfig(latent_dim=8, n_extra_layers=0)).eval()
    with pytest.raises(ValueError, match=r"^STVAE\.encode: expected mask \[1, 8\], got \(1, 4\)$"):
        vae.encode(torch.zeros(1, 8, 263), torch.ones(1, 4, dtype=torch.bool))


def test_pooling_never_lets_padding_into_a_frame_it_shares_with_a_real_one():
    pool = STPool(0)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1, 4, 22, 3, generator=g)
    mask = torch.tensor([[True, True, True, False]])  # frame 3 is padding, pooled with real frame 2
    garbage = x.clone()
    garbage[0, 3] = 1e3
    clean = x.clone()
    clean[0, 3] = 0.0
    out_garbage, m = pool(garbage, mask)
    out_clean, _ = pool(clean, mask)
    assert torch.equal(out_garbage, out_clean)
    assert m.tolist() == [[True, True]]


def test_an_odd_sinusoid_width_ends_in_a_zero_column_after_the_cosines_and_sines():
    t = torch.tensor([0.0, 3.0, 999.0])
    emb = TimestepEmbedding.frequencies(t, 5)
    assert emb.shape == (3, 5)
    assert torch.equal(emb[:, 4], torch.zeros(3))
    even = TimestepEmbedding.frequencies(t, 4)
    assert torch.equal(emb[:, :4], even)
    assert torch.allclose(even[:, 0], torch.cos(t)) and torch.allclose(even[:, 2], torch.sin(t))
