"""The training losses on cases whose value is known."""
from __future__ import annotations

import math

import numpy as np
import pytest

import torch

from hyperlora_core.training.losses import gaussian_kl, masked_mse, supcon_loss


def test_masked_mse_ignores_padding():
    pred = torch.zeros(2, 4, 3)
    target = torch.zeros(2, 4, 3)
    target[:, 3] = 100.0  # padding frame
    mask = torch.tensor([[True, True, True, False]] * 2)
    assert masked_mse(pred, target, mask) == 0.0
    target[0, 0] = 1.0
    assert torch.isclose(masked_mse(pred, target, mask), torch.tensor(3.0 / (6 * 3)))


def test_kl_of_the_prior_is_zero():
    mean, logvar = torch.zeros(1, 2, 7, 4), torch.zeros(1, 2, 7, 4)
    assert gaussian_kl(mean, logvar, torch.ones(1, 2, dtype=torch.bool)) == 0.0


def test_supcon_is_low_when_classes_cluster_and_high_when_they_mix():
    a, b = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0])
    labels = torch.tensor([0, 0, 1, 1])
    clustered = supcon_loss(torch.stack([a, a, b, b]), labels)
    mixed = supcon_loss(torch.stack([a, b, a, b]), labels)
    # Clustered: each anchor's one positive has logit 1/τ against one other at 1/τ and two at 0.
    tau = 0.07
    expected = -math.log(math.exp(0.0) / (math.exp(0.0) + 2 * math.exp(-1 / tau)))
    assert torch.isclose(clustered, torch.tensor(expected), atol=1e-5)
    assert mixed > clustered + 10


def test_supcon_without_positives_is_zero_and_differentiable():
    emb = torch.nn.functional.normalize(torch.randn(3, 4), dim=1).requires_grad_()
    loss = supcon_loss(emb, torch.tensor([0, 1, 2]))
    loss.backward()
    assert loss == 0.0


# ------------------------------------------------------------------ contact-foot speed (denoiser foot term)

def _clip_features(synthetic_joints, frames: int = 40):
    from hyperlora_core.motion import joints_to_features

    feats = joints_to_features(synthetic_joints(3, frames=frames + 1)).astype(np.float32)
    feats[:, 1] = 0.05  # the root walks forward 1 m/s, the feet follow the synthetic pose only
    return feats


def test_contact_foot_speed_is_the_planted_feet_speed_and_ignores_swing_frames_and_padding(synthetic_joints):
    from hyperlora_core.motion.skeleton import FEATURE_DIM
    from hyperlora_core.training.stages import contact_foot_speed

    feats = _clip_features(synthetic_joints)
    mean, std = np.zeros(FEATURE_DIM, np.float32), np.ones(FEATURE_DIM, np.float32)
    planted, swing = feats.copy(), feats.copy()
    planted[:, 259:263], swing[:, 259:263] = 1.0, 0.0
    x = torch.from_numpy(feats)[None]
    mask = torch.ones(1, len(feats), dtype=torch.bool)
    slow = contact_foot_speed(x, torch.from_numpy(planted)[None], mask, mean, std)
    fast_feats = feats.copy()
    fast_feats[:, 1] = 0.15  # three times the root speed: the planted feet slide 2 m/s faster
    fast = contact_foot_speed(torch.from_numpy(fast_feats)[None], torch.from_numpy(planted)[None], mask, mean, std)
    assert float(fast) > float(slow) + 2.0, (float(slow), float(fast))
    assert float(contact_foot_speed(x, torch.from_numpy(swing)[None], mask, mean, std)) == 0.0
    padded = torch.cat([x, torch.full((1, 8, FEATURE_DIM), 50.0)], 1)
    pad_target = torch.cat([torch.from_numpy(planted)[None], torch.ones(1, 8, FEATURE_DIM)], 1)
    pad_mask = torch.cat([mask, torch.zeros(1, 8, dtype=torch.bool)], 1)
    assert float(contact_foot_speed(padded, pad_target, pad_mask, mean, std)) == pytest.approx(float(slow), rel=1e-5)


def test_contact_foot_speed_has_a_gradient_towards_still_feet(synthetic_joints):
    from hyperlora_core.motion.skeleton import FEATURE_DIM
    from hyperlora_core.training.stages import contact_foot_speed

    feats = _clip_features(synthetic_joints)
    target = feats.copy()
    target[:, 259:263] = 1.0
    x = torch.from_numpy(feats)[None].requires_grad_(True)
    mask = torch.ones(1, len(feats), dtype=torch.bool)
    loss = contact_foot_speed(x, torch.from_numpy(target)[None], mask, np.zeros(FEATURE_DIM, np.float32),
                              np.ones(FEATURE_DIM, np.float32))
    loss.backward()
    assert x.grad[0, :, 1].abs().sum() > 0, "the root velocity gets a gradient"
