"""Losses of the three training stages (docs/design.md §4, Training)."""
from __future__ import annotations

import torch


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over real frames only; ``mask`` is ``[B, T]`` over the second axis of pred."""
    m = mask.to(pred.dtype).reshape(mask.shape + (1,) * (pred.dim() - mask.dim()))
    per = (pred - target).pow(2) * m
    return per.sum() / (m.sum() * pred[0, 0].numel()).clamp_min(1.0)


def masked_smooth_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    m = mask.to(pred.dtype).reshape(mask.shape + (1,) * (pred.dim() - mask.dim()))
    per = torch.nn.functional.smooth_l1_loss(pred, target, reduction="none", beta=beta) * m
    return per.sum() / (m.sum() * pred[0, 0].numel()).clamp_min(1.0)


def gaussian_kl(mean: torch.Tensor, logvar: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, exp(logvar)) || N(0, I)) per latent element, averaged over real latent frames."""
    kl = 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar)
    m = mask.to(kl.dtype).reshape(mask.shape + (1,) * (kl.dim() - mask.dim()))
    return (kl * m).sum() / (m.sum() * kl[0, 0].numel()).clamp_min(1.0)


def supcon_loss(embeddings: torch.Tensor, labels: torch.Tensor, temperature: float = 0.07) -> torch.Tensor:
    """Supervised contrastive loss (Khosla et al., 2020, Eq. 2, "L_out"), as the paper's L_supcon.

    ``embeddings`` are L2-normalised style embeddings ``[N, S]``; rows with the same label are positives.
    Anchors without any positive are left out of the mean.
    """
    n = embeddings.shape[0]
    logits = embeddings @ embeddings.T / temperature
    self_mask = torch.eye(n, dtype=torch.bool, device=embeddings.device)
    logits = logits.masked_fill(self_mask, float("-inf"))
    log_prob = logits - torch.logsumexp(logits, dim=1, keepdim=True)
    positives = (labels[:, None] == labels[None, :]) & ~self_mask
    count = positives.sum(1)
    has = count > 0
    if not has.any():
        return embeddings.sum() * 0.0
    pos_log_prob = torch.where(positives, log_prob, torch.zeros_like(log_prob)).sum(1)
    return -(pos_log_prob[has] / count[has]).mean()
