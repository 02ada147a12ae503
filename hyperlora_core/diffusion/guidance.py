"""Guidance arithmetic shared by the sampler: 3-way classifier-free guidance and the normalised
gradient step used by style-encoder and constraint guidance (docs/design.md §4 "Sampling").

Everything here is per sample: no quantity of one row ever depends on another row, which is what
lets batches mix styles, lengths and constraints freely.
"""
from __future__ import annotations

import torch


def cfg_combine(v_u: torch.Tensor, v_t: torch.Tensor, w_text: float) -> torch.Tensor:
    """Text classifier-free guidance: v_u + w_text (v_t − v_u)."""
    return v_u + w_text * (v_t - v_u)


def cfg3_combine(v_u: torch.Tensor, v_t: torch.Tensor, v_ts: torch.Tensor, w_text: float,
                 w_style: float) -> torch.Tensor:
    """3-way guidance: v_u + w_text (v_t − v_u) + w_style (v_ts − v_t)."""
    return v_u + w_text * (v_t - v_u) + w_style * (v_ts - v_t)


def latent_frame_mask(latent_mask: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """[B, T'] bool → a float mask broadcastable against a latent ``like`` [B, T', J, D]."""
    return latent_mask.to(like.dtype).view(latent_mask.shape + (1,) * (like.ndim - latent_mask.ndim))


def normalized_step(grad: torch.Tensor, latent_mask: torch.Tensor, lam: float, eps: float) -> torch.Tensor:
    """λ g / (‖g‖ + ε) with the norm per sample over real frames; padded frames get no step."""
    m = latent_frame_mask(latent_mask, grad)
    g = grad * m
    norm = g.flatten(1).pow(2).sum(1).sqrt()
    return lam * g / (norm + eps).view((-1,) + (1,) * (g.ndim - 1))


def style_loss(style_encoder, z0_hat: torch.Tensor, latent_mask: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L = ‖f_θ(ẑ0) − s‖² per sample ([B]); padded frames are excluded by the encoder's mask."""
    s_hat = style_encoder(z0_hat, latent_mask)
    return (s_hat - target.to(s_hat.dtype)).pow(2).sum(-1)


def reference_style_loss(style_encoder, z0_hat: torch.Tensor, latent_mask: torch.Tensor,
                         target: torch.Tensor) -> torch.Tensor:
    """style-salad's guidance loss per sample ([B]): mean over dims of (StyleMLP(ẑ0) − s)², where
    StyleMLP divides the token sum by real frames only (= J × our token mean) and is not normalised,
    while s is the unit embedding (``t2sm.py`` ``_style_guidance_loss``)."""
    raw = style_encoder.pooled(z0_hat, latent_mask) * z0_hat.shape[2]
    return (raw - target.to(raw.dtype)).pow(2).mean(-1)


def style_guidance_grad(style_encoder, schedule, z_t: torch.Tensor, v_hat: torch.Tensor, t: int,
                        latent_mask: torch.Tensor, target: torch.Tensor, rule: str = "paper",
                        reencode=None) -> tuple[torch.Tensor, torch.Tensor]:
    """g = ∇_{z_t} L(f_θ(α_t z_t − σ_t v̂), s) with v̂ detached; returns (g, L [B]). ``rule`` picks L:
    "paper" (:func:`style_loss`) or "reference" (:func:`reference_style_loss`). ``reencode(ẑ0, mask)``, when
    given, maps ẑ0 before f_θ reads it (``SamplerConfig.guidance_space`` "motion": through the VAE).

    Only ``z_t`` receives a gradient: the style encoder's parameters are never accumulated into.
    """
    loss_fn = {"paper": style_loss, "reference": reference_style_loss}[rule]
    with torch.enable_grad():
        z = z_t.detach().requires_grad_(True)
        z0_hat = schedule.predict_x0(z, v_hat.detach(), t)
        if reencode is not None:
            z0_hat = reencode(z0_hat, latent_mask)
        loss = loss_fn(style_encoder, z0_hat, latent_mask, target)
        (grad,) = torch.autograd.grad(loss.sum(), z)
    return grad, loss.detach()


def reference_unit_step(grad: torch.Tensor, latent_mask: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """style-salad's move g / max(‖g‖, eps), norm per sample (length 1: its scale multiplies the loss
    and is normalised away); padded frames get no step."""
    m = latent_frame_mask(latent_mask, grad)
    g = grad * m
    norm = g.flatten(1).pow(2).sum(1).sqrt().clamp_min(eps)
    return g / norm.view((-1,) + (1,) * (g.ndim - 1))
