"""The training losses on cases whose value is known."""
from __future__ import annotations

import math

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
