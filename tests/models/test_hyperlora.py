"""Style encoder f_θ and HyperLoRA f_ψ: identity at init, merged weights == low-rank FiLM, per-step tables."""
from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from hyperlora_core.models.config import DenoiserConfig, HyperLoRAConfig, StyleEncoderConfig
from hyperlora_core.models.denoiser import Denoiser
from hyperlora_core.models.hyperlora import HyperLoRA
from hyperlora_core.models.style_encoder import StyleEncoder

DEN = DenoiserConfig(latent_dim=8, width=32, n_heads=4, ff_dim=64, text_dim=24)
HYP = HyperLoRAConfig(style_dim=12, hidden_dim=20, rank=2, scale=1.0)
STY = StyleEncoderConfig(latent_dim=8, hidden_dim=16, style_dim=12)


@pytest.fixture
def models():
    torch.manual_seed(0)
    den = Denoiser(DEN).eval()
    return den, HyperLoRA(HYP, den.num_films, den.width).eval(), StyleEncoder(STY).eval()


def randomise_B(hyper: HyperLoRA, seed: int = 3) -> None:
    """What training does to the zero-initialised last layer of every head_B."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for net in hyper.nets:
            last = net.head_B[-1]
            last.weight.copy_(0.2 * torch.randn(last.weight.shape, generator=g))
            last.bias.copy_(0.2 * torch.randn(last.bias.shape, generator=g))


def styles(n: int = 2, seed: int = 4) -> torch.Tensor:
    return F.normalize(torch.randn(n, 12, generator=torch.Generator().manual_seed(seed)), dim=-1)


def denoiser_inputs(b: int):
    g = torch.Generator().manual_seed(9)
    return (torch.randn(b, 5, 7, 8, generator=g), torch.randint(0, 1000, (b,), generator=g),
            torch.randn(b, 4, 24, generator=g), torch.ones(b, 4, dtype=torch.bool), torch.ones(b, 5, dtype=torch.bool))


def test_factor_shapes(models):
    den, hyper, _ = models
    a, b = hyper.factors(styles(3))
    assert a.shape == (3, 20, 2, 32) and b.shape == (3, 20, 64, 2)
    assert hyper.merged_weights(styles(3), den).shape == (3, 20, 64, 32)
    assert hyper.film_table(styles(3), den, torch.tensor([999, 500, 1, 0])).shape == (3, 4, 20, 64)


def test_zero_initialised_adapter_leaves_the_denoiser_unchanged(models):
    den, hyper, _ = models
    s = styles(2)
    _, b = hyper.factors(s)
    assert torch.count_nonzero(b) == 0  # B(s) = 0 for every style
    weight, bias = den.film_weight()
    merged = hyper.merged_weights(s, den)
    torch.testing.assert_close(merged, weight.expand(2, -1, -1, -1))
    z, t, text, tmask, lmask = denoiser_inputs(2)
    phi = den.film_inputs(den.time_embedding(t))
    torch.testing.assert_close(torch.einsum("nfow,nw->nfo", merged, phi) + bias, den.base_film(t))
    stylized = hyper.stylized_film(s, t, den)
    torch.testing.assert_close(stylized, den.base_film(t))
    torch.testing.assert_close(den(z, t, text, tmask, lmask, film=stylized), den(z, t, text, tmask, lmask))


def test_merged_weights_equal_the_low_rank_film(models):
    den, hyper, _ = models
    randomise_B(hyper)
    s = styles(2)
    t = torch.tensor([980, 20])
    phi = den.film_inputs(den.time_embedding(t))
    _, bias = den.film_weight()
    merged = torch.einsum("nfow,nw->nfo", hyper.merged_weights(s, den), phi) + bias  # W' φ + b
    low_rank = den.base_film(t) + hyper.delta(s, phi)  # W φ + b + B (A φ)
    assert not torch.allclose(low_rank, den.base_film(t), atol=1e-4)  # the adapter does something
    torch.testing.assert_close(merged, low_rank, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(hyper.stylized_film(s, t, den), low_rank, rtol=1e-5, atol=1e-5)


def test_film_table_equals_computing_film_per_step(models):
    den, hyper, _ = models
    randomise_B(hyper)
    s = styles(3)
    steps = torch.tensor([980, 960, 500, 20, 0])
    table = hyper.film_table(s, den, steps)
    for k, step in enumerate(steps):
        per_step = hyper.stylized_film(s, step.repeat(3), den)
        torch.testing.assert_close(table[:, k], per_step, rtol=1e-5, atol=1e-5)


def test_styles_mixed_in_one_batch_equal_the_styles_run_separately(models):
    den, hyper, _ = models
    randomise_B(hyper)
    s = styles(2)
    z, t, text, tmask, lmask = denoiser_inputs(2)
    film = hyper.stylized_film(s, t, den)
    both = den(z, t, text, tmask, lmask, film=film)
    for b in range(2):
        alone = den(z[b:b + 1], t[b:b + 1], text[b:b + 1], tmask[b:b + 1], lmask[b:b + 1],
                    film=hyper.stylized_film(s[b:b + 1], t[b:b + 1], den))
        torch.testing.assert_close(both[b:b + 1], alone, rtol=1e-5, atol=1e-5)


def test_gradients_reach_the_hypernetwork_only_through_B_at_init(models):
    den, hyper, _ = models
    z, t, text, tmask, lmask = denoiser_inputs(2)
    den(z, t, text, tmask, lmask, film=hyper.stylized_film(styles(2), t, den)).square().mean().backward()
    assert hyper.nets[0].head_B[-1].weight.grad.abs().sum() > 0  # B's last layer learns first
    assert hyper.nets[0].head_A[-1].weight.grad.abs().sum() == 0  # A only matters once B is non-zero


def test_style_encoder_is_a_unit_norm_masked_mean(models):
    *_, enc = models
    z = torch.randn(2, 6, 7, 8)
    s = enc(z, torch.ones(2, 6, dtype=torch.bool))
    assert s.shape == (2, 12)
    torch.testing.assert_close(s.norm(dim=-1), torch.ones(2))
    torch.testing.assert_close(s, F.normalize(enc.mlp(z).mean(dim=(1, 2)), dim=-1))
    # padding frames (any content) are ignored
    padded = torch.cat([z, torch.randn(2, 3, 7, 8) * 100], dim=1)
    mask = torch.zeros(2, 9, dtype=torch.bool)
    mask[:, :6] = True
    torch.testing.assert_close(enc(padded, mask), s)
    # the reference divides by real frames, not frames x joints; normalising makes that the same s
    ref = F.normalize(enc.mlp(z).sum(dim=(1, 2)) / 6, dim=-1)
    torch.testing.assert_close(enc(z), ref)


def test_adapter_module_names_match_the_reference(models):
    _, hyper, enc = models
    assert {k.split(".")[1] for k in enc.state_dict()} == {"0", "2", "4", "6"}  # style_encoder.mlp.<i>
    keys = set(hyper.nets[0].state_dict())
    assert {"project.0.weight", "project.2.weight", "head_A.0.weight", "head_A.1.weight", "head_A.3.weight",
            "head_B.0.bias", "head_B.3.weight"} <= keys
    assert hyper.nets[0].head_A[3].weight.shape == (2 * 32, 12)  # r·W rows
    assert hyper.nets[0].head_B[3].weight.shape == (64 * 2, 12)  # 2W·r rows


# ------------------------------------------------------------------------- what mutation testing found unpinned

def test_a_stylized_film_for_one_timestep_is_the_same_for_every_style_row(models):
    den, hyper, _ = models
    randomise_B(hyper)
    s = styles(2)
    shared = hyper.stylized_film(s, torch.tensor([500]), den)  # one timestep, broadcast to the 2 styles
    per_row = hyper.stylized_film(s, torch.tensor([500, 500]), den)
    assert shared.shape == (2, den.num_films, 2 * den.width)
    torch.testing.assert_close(shared, per_row)
    torch.testing.assert_close(shared[1], hyper.stylized_film(s[1:], torch.tensor([500]), den)[0])


def test_the_factors_of_A_start_kaiming_uniform_and_unbiased_and_B_at_zero():
    hyper = HyperLoRA(HYP, 3, 32)
    bound = 1.0 / 12**0.5  # kaiming_uniform(a=√5) on fan_in = style_dim: gain √(1/3) · √(3 / fan_in)
    for net in hyper.nets:
        w = net.head_A[-1].weight
        assert 0.95 * bound < float(w.detach().abs().max()) <= bound + 1e-6, "A's last layer: kaiming uniform, a=√5"
        assert torch.count_nonzero(net.head_A[-1].bias) == 0
        assert torch.count_nonzero(net.head_A[1].bias) > 0, "only the last layer's bias starts at zero"
        assert torch.count_nonzero(net.head_B[-1].weight) == 0 and torch.count_nonzero(net.head_B[-1].bias) == 0


def test_a_film_output_width_other_than_2W_is_honoured():
    hyper = HyperLoRA(HYP, 2, 8, film_out=10)
    a, b = hyper.factors(styles(3))
    assert a.shape == (3, 2, 2, 8) and b.shape == (3, 2, 10, 2)
    assert HyperLoRA(HYP, 2, 8).film_out == 16


def test_wrong_styles_and_denoisers_are_refused_naming_the_shapes(models):
    den, hyper, _ = models
    with pytest.raises(ValueError, match=r"HyperLoRA: expected s \[N, 12\], got \(2, 13\)"):
        hyper.factors(torch.zeros(2, 13))
    with pytest.raises(ValueError, match=r"HyperLoRA: expected s \[N, 12\], got \(12,\)"):
        hyper.factors(torch.zeros(12))
    fewer = HyperLoRA(HYP, den.num_films - 1, den.width)
    with pytest.raises(ValueError, match=rf"HyperLoRA built for {den.num_films - 1} generators of width "
                                         rf"{den.width}, denoiser has {den.num_films} of width {den.width}"):
        fewer.merged_weights(styles(1), den)
    narrower = HyperLoRA(HYP, den.num_films, den.width // 2)
    with pytest.raises(ValueError, match="denoiser has"):
        narrower.film_table(styles(1), den, torch.tensor([10]))


def test_the_update_scales_with_the_configured_scale_and_nothing_else(models):
    den, hyper, _ = models
    randomise_B(hyper)
    half = HyperLoRA(dataclasses.replace(HYP, scale=0.5), den.num_films, den.width)
    half.load_state_dict(hyper.state_dict())
    s, t = styles(2), torch.tensor([100, 700])
    torch.testing.assert_close(half.delta(s, den.film_inputs(den.time_embedding(t))),
                               0.5 * hyper.delta(s, den.film_inputs(den.time_embedding(t))))
    base = den.base_film(t)
    torch.testing.assert_close(half.stylized_film(s, t, den) - base, 0.5 * (hyper.stylized_film(s, t, den) - base))
    weight, _ = den.film_weight()
    torch.testing.assert_close(half.merged_weights(s, den) - weight, 0.5 * (hyper.merged_weights(s, den) - weight))
    steps = torch.tensor([999, 500, 0])
    table = den.film_from_phi(den.film_inputs(den.time_embedding(steps)))[None]
    torch.testing.assert_close(half.film_table(s, den, steps) - table, 0.5 * (hyper.film_table(s, den, steps) - table))
