"""Constraint guidance: the losses, per-length decoding, and that guidance lowers the losses."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.constraints import (ConstraintGuide, MotionConstraints, constraint_losses,
                                                  decode_latents, foot_contact_loss)
from hyperlora_core.diffusion.sampler import StylizedSampler, initial_noise, lengths_to_mask
from hyperlora_core.motion import features_to_joints_torch
from hyperlora_core.motion.skeleton import FEET

from .conftest import random_styles, random_text, uncond_text

MEAN = np.zeros(263, dtype=np.float32)
STD = np.full(263, 0.1, dtype=np.float32)


def test_decode_latents_matches_decoding_each_clip_alone(tiny):
    lengths = torch.tensor([5, 3, 5, 2])
    z = initial_noise([1, 2, 3, 4], lengths.tolist(), tiny.J, tiny.D)
    with torch.no_grad():
        batch = decode_latents(tiny.vae, z, lengths)
        assert batch.shape == (4, 20, 263)
        for b, n in enumerate(lengths.tolist()):
            alone = tiny.vae.decode(z[b : b + 1, :n])
            assert torch.allclose(batch[b, : 4 * n], alone[0], atol=1e-5)
            assert bool((batch[b, 4 * n :] == 0).all())
        # decoding the padded batch in one call would NOT match (the decoder has no mask)
        naive = tiny.vae.decode(z)
    assert not torch.allclose(naive[1, :12], batch[1, :12], atol=1e-5)


def test_constraint_losses_zero_at_target_and_masked():
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, 12, 263, generator=g) * 0.05
    lengths = torch.tensor([12, 8])
    joints = features_to_joints_torch(feats, lengths)
    c = MotionConstraints(root_xz=joints[:, :, 0, [0, 2]], keyframes=joints,
                          keyframe_mask=torch.zeros(2, 12, dtype=torch.bool).index_fill(1, torch.tensor([3, 7]), True))
    parts = constraint_losses(joints, lengths, c)
    assert torch.allclose(parts["root"], torch.zeros(2), atol=1e-10)
    assert torch.allclose(parts["keyframe"], torch.zeros(2), atol=1e-10)
    shifted = MotionConstraints(root_xz=c.root_xz + torch.tensor([1.0, 0.0]), keyframes=c.keyframes + 0.5,
                                keyframe_mask=c.keyframe_mask)
    parts = constraint_losses(joints, lengths, shifted)
    assert torch.allclose(parts["root"], torch.ones(2), atol=1e-6)  # frames past a clip's length never count
    assert torch.allclose(parts["keyframe"], torch.full((2,), 0.75), atol=1e-6)
    # a shorter target is padded as "unconstrained"; an all-False row is inactive
    short = MotionConstraints(root_xz=torch.zeros(2, 4, 2), root_mask=torch.tensor([[True] * 4, [False] * 4]))
    assert short.active_rows().tolist() == [True, False]
    assert constraint_losses(joints, lengths, short)["root"][1] == 0
    with pytest.raises(ValueError):
        MotionConstraints(keyframes=joints)  # keyframes need a mask


def _constrained_run(tiny, constraints, lam, steps=10, style=True):
    guide = ConstraintGuide(tiny.vae, MEAN, STD)
    cfg = SamplerConfig(steps=steps, constraint_lambda=lam)
    sampler = StylizedSampler(tiny.denoiser, tiny.style_encoder, tiny.hyperlora, cfg=cfg, constraint_guide=guide)
    lengths = [8, 8, 6]
    z = initial_noise([41, 42, 43], lengths, tiny.J, tiny.D)
    tok, mask = random_text(3, 9)
    ut, um = uncond_text()
    lm = lengths_to_mask(torch.tensor(lengths))
    out = sampler.sample(z, lm, tok, mask, ut, um, style=random_styles(3, tiny.S, 9) if style else None,
                         constraints=constraints if lam > 0 else None)
    with torch.no_grad():
        parts = guide.losses(out.z0, torch.tensor(lengths), constraints)
    return parts, out


def test_constraint_guidance_lowers_trajectory_loss(tiny):
    T = 32
    frames = torch.arange(T, dtype=torch.float32)
    target = torch.stack([0.3 * torch.sin(frames / 6), 0.05 * frames], -1)[None].repeat(3, 1, 1)
    mask = torch.ones(3, T, dtype=torch.bool)
    mask[2] = False  # row 2 unconstrained: it must come out exactly as without guidance
    c = MotionConstraints(root_xz=target, root_mask=mask)
    off, out_off = _constrained_run(tiny, c, 0.0)
    on, out_on = _constrained_run(tiny, c, 0.75)
    assert bool((on["root"][:2] < off["root"][:2]).all()), (on, off)
    assert torch.allclose(out_on.z0[2], out_off.z0[2], atol=1e-5)
    assert len(out_on.constraint_losses) == 10 and torch.isnan(out_on.constraint_losses[0][1][2])


def test_constraint_guidance_lowers_keyframe_loss(tiny):
    T = 32
    key = torch.zeros(3, T, 22, 3)
    key[:, 0] = torch.tensor([0.0, 0.9, 0.0])
    key[:, 20] = torch.tensor([0.5, 0.9, 1.0])
    kmask = torch.zeros(3, T, 22, dtype=torch.bool)
    kmask[:, [0, 20], 0] = True  # the pelvis at two frames
    c = MotionConstraints(keyframes=key, keyframe_mask=kmask)
    off, _ = _constrained_run(tiny, c, 0.0, style=False)
    on, _ = _constrained_run(tiny, c, 0.75, style=False)
    assert bool((on["keyframe"] < off["keyframe"]).all()), (on, off)


def test_foot_contact_loss_is_the_sliding_of_planted_toes_only():
    T = 21
    still = torch.zeros(1, T, 22, 3)
    still[..., 1] = 0.3  # every joint in the air
    still[:, :, list(FEET), 1] = 0.0  # toes on the floor, not moving
    sliding = still.clone()
    sliding[:, :, 10, 0] = torch.arange(T) / 20.0  # left toe slides at 1 m/s on the floor (20 fps)
    airborne = sliding.clone()
    airborne[:, :, 10, 1] = 0.3  # the same motion 30 cm up: a swing, not a slide
    lengths = torch.tensor([T])
    assert foot_contact_loss(still, lengths).item() == 0.0
    assert foot_contact_loss(sliding, lengths).item() == pytest.approx(torch.sigmoid(torch.tensor(5.0)).item(), rel=1e-5)
    assert foot_contact_loss(airborne, lengths).item() < 1e-9
    short = foot_contact_loss(torch.cat([sliding, still]), torch.tensor([T, 5]))
    assert short[1].item() == 0.0 and short[0].item() == pytest.approx(foot_contact_loss(sliding, lengths).item())


def test_foot_contact_guidance_lowers_the_sliding_of_every_row(tiny):
    def run(lam):
        guide = ConstraintGuide(tiny.vae, MEAN, STD)
        cfg = SamplerConfig(steps=10, foot_lambda=lam)
        sampler = StylizedSampler(tiny.denoiser, tiny.style_encoder, tiny.hyperlora, cfg=cfg, constraint_guide=guide)
        lengths = [8, 8, 6]
        tok, mask = random_text(3, 9)
        ut, um = uncond_text()
        out = sampler.sample(initial_noise([41, 42, 43], lengths, tiny.J, tiny.D), lengths_to_mask(torch.tensor(lengths)),
                             tok, mask, ut, um, style=random_styles(3, tiny.S, 9))
        with torch.no_grad():
            joints = guide.joints(out.z0, torch.tensor(lengths))
        return foot_contact_loss(joints, torch.tensor(lengths) * 4), out

    off, out_off = run(0.0)
    on, out_on = run(0.75)
    assert bool((on < off).all()), (on, off)
    assert out_off.foot_losses == [] and len(out_on.foot_losses) == 10
    with pytest.raises(ValueError, match="foot-contact guidance needs a constraint_guide"):
        StylizedSampler(tiny.denoiser, tiny.style_encoder, tiny.hyperlora, cfg=SamplerConfig(steps=2, foot_lambda=1.0)
                        ).sample(initial_noise([1], [4], tiny.J, tiny.D), lengths_to_mask(torch.tensor([4])),
                                 *random_text(1, 1), *uncond_text())


def _foot_loss_by_hand(joints: np.ndarray, n: int, fps: float = 20.0) -> float:
    """The documented loss of one clip written out: mean over its n − 1 real steps of Σ_toes σ((0.05 − h) / 0.01) ·
    (Δx² + Δz²) · fps², the contact weight taken at the step's first frame."""
    total = 0.0
    for t in range(n - 1):
        for toe in FEET:
            h = joints[t, toe, 1]
            d = joints[t + 1, toe] - joints[t, toe]
            total += 1.0 / (1.0 + np.exp(-(0.05 - h) / 0.01)) * (d[0] ** 2 + d[2] ** 2) * fps**2
    return total / max(n - 1, 1)


def test_foot_contact_loss_equals_the_written_out_sum_per_clip_and_ignores_padding():
    rng = np.random.default_rng(3)
    T = 9
    j = np.zeros((3, T, 22, 3))
    j[..., 1] = 0.5
    for b in range(3):  # each toe its own speeds in x and z, and heights around the contact band that change
        j[b, :, 10] = np.cumsum(rng.normal(0, [0.03, 0.0, 0.01], (T, 3)), 0) + [0, 0.05, 0]
        j[b, :, 11] = np.cumsum(rng.normal(0, [0.005, 0.0, 0.04], (T, 3)), 0) + [0, 0.04, 0]
        j[b, :, 10, 1] += rng.uniform(-0.02, 0.02, T)
        j[b, :, 11, 1] += rng.uniform(-0.02, 0.02, T)
    for toe in FEET:
        j[1, 5:, toe, 0] += 3.0 * np.arange(1, T - 4)  # padding slides fast: must not count
    lengths = [T, 5, 2]  # the last clip has one real step
    got = foot_contact_loss(torch.from_numpy(j), torch.tensor(lengths))
    assert got.dtype == torch.float64
    want = [_foot_loss_by_hand(j[b], n) for b, n in enumerate(lengths)]
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12)
    at10 = foot_contact_loss(torch.from_numpy(j), torch.tensor(lengths), fps=10.0)
    np.testing.assert_allclose(at10.numpy(), [_foot_loss_by_hand(j[b], n, 10.0) for b, n in enumerate(lengths)],
                               rtol=1e-12)
    assert foot_contact_loss(torch.from_numpy(j[:1]), torch.tensor([1])).item() == 0.0  # no step: no loss, no NaN


def test_foot_guidance_scores_the_decoded_x0_over_four_frames_per_latent_step(tiny):
    from hyperlora_core.diffusion.schedule import DDIMSchedule

    guide = ConstraintGuide(tiny.vae, MEAN, STD)
    schedule = DDIMSchedule()
    lengths = torch.tensor([6, 3])
    z_t = initial_noise([5, 6], [6, 6], tiny.J, tiny.D)
    v = 0.5 * initial_noise([7, 8], [6, 6], tiny.J, tiny.D)
    grad, loss = guide.foot_grad(schedule, z_t, v, 500, lengths)
    with torch.no_grad():
        joints = guide.joints(schedule.predict_x0(z_t, v, 500), lengths)
    torch.testing.assert_close(loss, foot_contact_loss(joints, lengths * 4), rtol=1e-6, atol=0.0)
    assert grad.shape == z_t.shape and bool(torch.isfinite(grad).all()) and grad.abs().sum() > 0
