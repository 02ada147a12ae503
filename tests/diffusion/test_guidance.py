"""Guidance arithmetic on values worked out by hand: CFG, the normalised steps, the style losses, their gradient."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.diffusion.guidance import (cfg3_combine, cfg_combine, normalized_step, reference_style_loss,
                                               reference_unit_step, style_guidance_grad, style_loss)
from hyperlora_core.diffusion.schedule import DDIMSchedule
from hyperlora_core.models.config import StyleEncoderConfig
from hyperlora_core.models.style_encoder import StyleEncoder


def test_text_and_three_way_guidance_follow_their_formulas():
    v_u, v_t, v_ts = torch.tensor([1.0]), torch.tensor([3.0]), torch.tensor([4.0])
    assert float(cfg_combine(v_u, v_t, 2.0)) == 5.0  # 1 + 2 (3 - 1)
    assert float(cfg3_combine(v_u, v_t, v_ts, 2.0, 0.5)) == 5.5  # 1 + 2 (3 - 1) + 0.5 (4 - 3)
    assert float(cfg3_combine(v_u, v_t, v_ts, 1.0, 0.0)) == 3.0, "w_text 1, w_style 0: the text prediction"


def _mask(lengths, T=4):
    return torch.arange(T)[None, :] < torch.tensor(lengths)[:, None]


def test_a_normalised_step_has_length_lambda_over_real_frames_and_is_zero_on_padding():
    g = torch.zeros(2, 4, 1, 1)
    g[0, :2, 0, 0] = torch.tensor([3.0, 4.0])  # norm 5 over the 2 real frames
    g[0, 2:, 0, 0] = 100.0  # padding: must neither count nor move
    g[1, :, 0, 0] = torch.tensor([0.0, 6.0, 8.0, 0.0])
    step = normalized_step(g, _mask([2, 4]), lam=2.0, eps=0.0)
    torch.testing.assert_close(step[0, :, 0, 0], torch.tensor([1.2, 1.6, 0.0, 0.0]))
    torch.testing.assert_close(step[1, :, 0, 0], torch.tensor([0.0, 1.2, 1.6, 0.0]))
    with_eps = normalized_step(g, _mask([2, 4]), lam=2.0, eps=5.0)  # λ g / (‖g‖ + ε) = 2 g / 10
    torch.testing.assert_close(with_eps[0, :2, 0, 0], torch.tensor([0.6, 0.8]))


def test_the_reference_unit_step_is_unit_length_zero_on_padding_and_finite_for_a_zero_gradient():
    g = torch.zeros(2, 4, 1, 1)
    g[0, :2, 0, 0] = torch.tensor([3.0, 4.0])
    g[0, 2:, 0, 0] = 7.0
    step = reference_unit_step(g, _mask([2, 4]))
    torch.testing.assert_close(step[0, :, 0, 0], torch.tensor([0.6, 0.8, 0.0, 0.0]))
    assert torch.isfinite(step).all() and float(step[1].abs().sum()) == 0.0, "no direction: no move, no NaN"


@pytest.fixture
def encoder():
    torch.manual_seed(0)
    return StyleEncoder(StyleEncoderConfig(latent_dim=4, hidden_dim=8, style_dim=6)).eval()


def test_style_losses_see_real_frames_only(encoder):
    z = torch.randn(2, 5, 7, 4)
    mask = _mask([3, 5], T=5)
    target = torch.nn.functional.normalize(torch.randn(2, 6), dim=-1)
    noisy = z.clone()
    noisy[0, 3:] = 1e3  # padding of clip 0
    for loss in (style_loss, reference_style_loss):
        torch.testing.assert_close(loss(encoder, noisy, mask, target), loss(encoder, z, mask, target))
    s_hat = encoder(z, mask)
    torch.testing.assert_close(style_loss(encoder, z, mask, target), (s_hat - target).pow(2).sum(-1))
    raw = encoder.pooled(z, mask) * 7
    torch.testing.assert_close(reference_style_loss(encoder, z, mask, target), (raw - target).pow(2).mean(-1))
    for loss in (style_loss, reference_style_loss):  # a float64 reference embedding does not promote the loss
        assert loss(encoder, z, mask, target.double()).dtype == torch.float32


def test_the_guidance_gradient_is_the_papers_by_default_and_moves_only_z(encoder):
    sch = DDIMSchedule()
    z, v = torch.randn(2, 5, 7, 4), torch.randn(2, 5, 7, 4)
    mask = _mask([3, 5], T=5)
    target = torch.nn.functional.normalize(torch.randn(2, 6), dim=-1)
    g, loss = style_guidance_grad(encoder, sch, z, v, 500, mask, target)
    g_paper, loss_paper = style_guidance_grad(encoder, sch, z, v, 500, mask, target, "paper")
    torch.testing.assert_close(g, g_paper)
    torch.testing.assert_close(loss, style_loss(encoder, sch.predict_x0(z, v, 500), mask, target))
    assert float(g[0, 3:].abs().sum()) == 0.0, "padded frames get no gradient"
    assert all(p.grad is None for p in encoder.parameters())
    g_ref, _ = style_guidance_grad(encoder, sch, z, v, 500, mask, target, "reference")
    assert not torch.allclose(g_ref, g)


def test_a_reencode_map_is_applied_to_z0_before_the_style_encoder_reads_it(encoder):
    sch = DDIMSchedule()
    z, v = torch.randn(2, 5, 7, 4), torch.randn(2, 5, 7, 4)
    mask = _mask([3, 5], T=5)
    target = torch.nn.functional.normalize(torch.randn(2, 6), dim=-1)
    seen = []

    def reencode(z0, m):
        seen.append((z0.detach().clone(), m))
        return torch.tanh(z0) * 2.0

    g, loss = style_guidance_grad(encoder, sch, z, v, 500, mask, target, reencode=reencode)
    assert len(seen) == 1 and torch.equal(seen[0][0], sch.predict_x0(z, v, 500)) and seen[0][1] is mask
    zz = z.clone().requires_grad_(True)
    want = style_loss(encoder, torch.tanh(sch.predict_x0(zz, v, 500)) * 2.0, mask, target)
    (g_want,) = torch.autograd.grad(want.sum(), zz)
    torch.testing.assert_close(loss, want.detach())
    torch.testing.assert_close(g, g_want)
    g_plain, _ = style_guidance_grad(encoder, sch, z, v, 500, mask, target)
    assert not torch.allclose(g, g_plain)


def test_the_reference_unit_step_normalises_each_sample_over_all_its_joints_and_channels_even_when_small():
    g = torch.zeros(2, 3, 2, 2)
    g[0, 0] = torch.tensor([[0.003, 0.0], [0.0, 0.004]])  # norm 0.005: far below 1, still made unit
    g[1, 1] = torch.tensor([[6.0, 0.0], [0.0, 8.0]])      # norm 10
    step = reference_unit_step(g, _mask([3, 3], T=3))
    torch.testing.assert_close(step[0, 0], torch.tensor([[0.6, 0.0], [0.0, 0.8]]))
    torch.testing.assert_close(step[1, 1], torch.tensor([[0.6, 0.0], [0.0, 0.8]]))
    for b in range(2):
        assert float(step[b].pow(2).sum().sqrt()) == pytest.approx(1.0, abs=1e-6)
