"""The networks at their edges: dropout acts only while training, masks of any dtype read as bool,
padding never reaches a pooled frame, odd sinusoid widths get their zero column, and the shape
refusals print the shape they were given."""
from __future__ import annotations

import re

import pytest
import torch

from hyperlora_core.models.attention import MultiheadAttention
from hyperlora_core.models.config import DenoiserConfig, VAEConfig
from hyperlora_core.models.denoiser import Denoiser
from hyperlora_core.models.layers import TimestepEmbedding
from hyperlora_core.models.skeleton_conv import MultiLinear, STPool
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


def _denoiser(n_layers: int = 5) -> Denoiser:
    torch.manual_seed(0)
    return Denoiser(DenoiserConfig(latent_dim=8, width=32, n_heads=4, ff_dim=64, text_dim=24,
                                   n_layers=n_layers)).eval()


def test_each_row_of_the_film_table_drives_its_own_layer():
    den = _denoiser()
    z, t, text = _denoiser_inputs(den)
    mask = torch.ones(2, 3, dtype=torch.bool)
    with torch.no_grad():
        table = den.base_film(t)
        plain = den(z, None, text, mask, film=table)
        for f in range(den.num_films):
            bumped = table.clone()
            bumped[:, f] += 0.5
            assert not torch.allclose(den(z, None, text, mask, film=bumped), plain, atol=1e-5), den.film_names()[f]


def test_one_timestep_is_shared_by_every_row_of_the_batch():
    den = _denoiser(3)
    z, _, text = _denoiser_inputs(den)
    mask = torch.ones(2, 3, dtype=torch.bool)
    with torch.no_grad():
        assert torch.allclose(den(z, torch.tensor([250]), text, mask), den(z, torch.tensor([250, 250]), text, mask),
                              atol=1e-6)


def test_the_denoiser_asks_for_timesteps_or_a_film_table_and_names_a_wrong_table():
    den = _denoiser(3)
    z, t, text = _denoiser_inputs(den)
    mask = torch.ones(2, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"^Denoiser: give timesteps t or a film table$"):
        den(z, None, text, mask)
    with pytest.raises(ValueError, match=r"^Denoiser: expected film \[2, 12, 64\], got \(2, 11, 64\); "
                                         r"t must be \[B\] or \[1\]$"):
        den(z, None, text, mask, film=torch.zeros(2, 11, 64))


def test_nan_in_text_padding_or_latent_padding_never_reaches_a_real_frame():
    den = _denoiser(3)
    z, t, text = _denoiser_inputs(den)
    tmask = torch.tensor([[True, True, False], [True, False, False]])
    lmask = torch.tensor([[True, True, True, False], [True, True, False, False]])
    dirty_text, dirty_z = text.clone(), z.clone()
    dirty_text[~tmask] = float("nan")
    dirty_z[~lmask] = float("nan")
    with torch.no_grad():
        clean = den(z, t, text, tmask, lmask)
        dirty = den(dirty_z, t, dirty_text, tmask, lmask.long())
    assert torch.allclose(dirty[lmask], clean[lmask], atol=1e-6)


def _vae() -> STVAE:
    torch.manual_seed(0)
    return STVAE(VAEConfig(latent_dim=8, n_extra_layers=0)).eval()


@pytest.mark.parametrize("shape", [(1, 8, 262), (8, 263)])
def test_the_vae_encoder_names_an_input_of_the_wrong_rank_or_width(shape):
    with pytest.raises(ValueError, match=rf"^STVAE\.encode: expected x \[B, T, 263\], got "
                                         rf"{re.escape(str(shape))}$"):
        _vae().encode(torch.zeros(shape))


@pytest.mark.parametrize("shape", [(1, 2, 6, 8), (1, 2, 7, 9), (2, 7, 8)])
def test_the_vae_decoder_names_a_latent_wrong_in_any_one_dimension(shape):
    with pytest.raises(ValueError, match=rf"^STVAE\.decode: expected z \[B, T', 7, 8\], got "
                                         rf"{re.escape(str(shape))}$"):
        _vae().decode(torch.zeros(shape))


def test_the_vae_encoder_reads_an_integer_mask_and_never_sees_the_padding():
    vae = _vae()
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1, 8, 263, generator=g)
    mask = torch.tensor([[True] * 5 + [False] * 3])
    dirty = x.clone()
    dirty[0, 5:] = 1e4
    with torch.no_grad():
        mean_clean, _ = vae.encode(x, mask)
        mean_dirty, _ = vae.encode(dirty, mask.long())
    assert torch.equal(mean_clean, mean_dirty)


def test_pooling_an_odd_frame_count_drops_the_last_frame():
    pool = STPool(0)
    x = torch.randn(1, 5, 22, 3, generator=torch.Generator().manual_seed(0))
    out, m = pool(x, torch.ones(1, 5, dtype=torch.bool))
    even, _ = pool(x[:, :4], torch.ones(1, 4, dtype=torch.bool))
    assert out.shape == (1, 2, 12, 3) and torch.equal(out, even) and m.tolist() == [[True, True]]


def test_a_multilinear_without_bias_is_the_plain_per_joint_product():
    torch.manual_seed(0)
    layer = MultiLinear(3, 4, 5, bias=False)
    x = torch.randn(2, 6, 5, 3)
    expected = torch.stack([x[..., n, :] @ layer.weight[n] for n in range(5)], dim=-2)
    assert layer.bias is None and torch.allclose(layer(x), expected, atol=1e-6)
