"""The networks are built as their configs say: dropout rates, activations, head sizes, initialisation, and
the refusals of inputs of the wrong shape. Eval-mode outputs cannot show these; training runs would."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.models.attention import MultiheadAttention
from hyperlora_core.models.config import DenoiserConfig, StyleEncoderConfig
from hyperlora_core.models.denoiser import Denoiser
from hyperlora_core.models.skeleton_conv import MultiLinear
from hyperlora_core.models.style_encoder import StyleEncoder

CFG = DenoiserConfig(latent_dim=8, width=32, n_heads=4, ff_dim=64, text_dim=24, dropout=0.3)


@pytest.mark.parametrize("activation", ["gelu", "relu"])
def test_every_dropout_and_attention_of_the_denoiser_uses_the_configured_rate_and_activation(activation):
    den = Denoiser(CFG.replace(activation=activation))
    rates = {m.p for m in den.modules() if isinstance(m, torch.nn.Dropout)}
    assert rates == {0.3}
    attentions = [m for m in den.modules() if isinstance(m, MultiheadAttention)]
    assert len(attentions) == 3 * CFG.n_layers and {a.dropout for a in attentions} == {0.3}
    assert {a.head_dim for a in attentions} == {8} and all(type(a.head_dim) is int for a in attentions)
    layers = [m for m in den.modules() if hasattr(m, "act")]
    want = torch.nn.functional.relu if activation == "relu" else torch.nn.functional.gelu
    assert layers and all(layer.act is want for layer in layers)
    assert all(type(layer.head_dim) is int and layer.head_dim == 8 for layer in layers)


def test_attention_defaults_to_no_dropout_and_refuses_a_width_the_heads_do_not_divide():
    assert MultiheadAttention(12, 3).dropout == 0.0
    with pytest.raises(ValueError, match=r"^d_model 10 is not divisible by n_heads 4$"):
        MultiheadAttention(10, 4)


def test_multilinear_starts_as_nn_linear_does_per_slot():
    torch.manual_seed(0)
    lin = MultiLinear(16, 200, n=5)
    bound = 1.0 / 16 ** 0.5
    for p in (lin.weight.detach(), lin.bias.detach()):
        assert float(p.abs().max()) <= bound
        assert float(p.min()) < -0.9 * bound and float(p.max()) > 0.9 * bound  # the whole (-b, b) is drawn
    assert MultiLinear(4, 3, n=2, bias=False).bias is None


def test_the_style_encoder_names_the_shapes_it_refuses():
    enc = StyleEncoder(StyleEncoderConfig(latent_dim=8, hidden_dim=16, style_dim=16))
    with pytest.raises(ValueError, match=r"^StyleEncoder: expected z \[B, T', J, 8\], got \(2, 3, 7, 9\)$"):
        enc(torch.zeros(2, 3, 7, 9))
    with pytest.raises(ValueError, match=r"^StyleEncoder: expected z \[B, T', J, 8\], got \(2, 3, 8\)$"):
        enc(torch.zeros(2, 3, 8))
    with pytest.raises(ValueError, match=r"^StyleEncoder: expected latent_mask \(2, 3\), got \(2, 4\)$"):
        enc(torch.zeros(2, 3, 7, 8), torch.ones(2, 4, dtype=torch.bool))


def test_a_zero_one_latent_mask_pools_as_its_boolean_twin():
    enc = StyleEncoder(StyleEncoderConfig(latent_dim=8, hidden_dim=16, style_dim=16)).eval()
    z = torch.randn(2, 5, 7, 8)
    mask = torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1]])
    with torch.no_grad():
        torch.testing.assert_close(enc(z, mask), enc(z, mask.bool()), rtol=0, atol=0)
        torch.testing.assert_close(enc(z[:1, :3]), enc(z[:1], mask[:1].bool()), rtol=0, atol=1e-7)
