"""Test-time fit of the FiLM factors to one style reference: an opt-in mode, not the paper's feed-forward method
(docs/fidelity.md, "Fitting the reference at sampling time").

The paper's f_ψ maps f_θ(reference) to rank-r factors (A, B) of every FiLM generator in one pass (Sec. 4.1, Eqs.
11-12). The FiLM oracle (eval/film_oracle.py) showed that for styles unlike the training ones the FiLM path can carry
the style while f_ψ's image cannot: free factors fitted on the style's clips reach WideLegs' stance where f_ψ gives
none. This module does that fit on the one clip a user hands in, so it is usable on any reference:

    A, B ← f_ψ(f_θ(z_ref))                                       the paper's factors as the start
    repeat ``reference_fit_steps`` Adam steps on
        L(A, B) = ‖ v̂(z_t, t, ∅; (W + B A) φ(e_t) + b) − v ‖²    t drawn from the sampler's own timesteps
                                                              (the noisiest of them with reference_fit_noisiest)

plus, with ``reference_fit_prior`` μ > 0, μ (‖A − A₀‖² + ‖B − B₀‖²) / (‖A₀‖² + ‖B₀‖²): a pull towards f_ψ's
start (as L2-SP does for fine-tuning), so what one clip leaves free keeps what f_ψ learned from all the training
clips of a style; with z_t the reference's VAE-mean latent noised at t (a fresh draw of ``reference_fit_batch`` (t, noise) pairs a
step). ∅ is the empty prompt by default: then the factors explain the whole clip, content included. With
``reference_fit_prompt="caption"`` the denoiser reads the reference's own caption where its source has one (100STYLE's
content captions, a HumanML3D library's texts), as the adapter was trained, so the text explains what the clip does
and the factors are left with how. The timesteps are the sampler's because the factors are only
ever read there (the FiLM tables are per step). Every draw comes from a generator seeded by ``reference_fit_seed``, and
each reference is fitted alone, so its tables depend only on the reference, the models and the settings, never on the
batch it arrives in.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

__all__ = ["fit_prompt", "fit_reference_factors", "reference_film_tables"]


def fit_reference_factors(bundle, sampler, z_ref: torch.Tensor, s_ref: torch.Tensor, text: str = "",
                          ) -> tuple[torch.Tensor, torch.Tensor, list[float]]:
    """Fit (A [1, F, r, W], B [1, F, 2W, r]) to one reference latent ``z_ref [T', J, D]`` (every frame real),
    starting from f_ψ at its embedding ``s_ref [S]``, with the denoiser conditioned on ``text``; the sampler's
    config gives steps, learning rate, batch and seed, its schedule the noising. Returns the factors (detached)
    and the loss of every step (the prior's term included)."""
    cfg, den, hyper = sampler.cfg, bundle.denoiser, bundle.hyperlora
    if hyper is None:
        raise ValueError("reference fit: the bundle has no hypernetwork to start the factors from")
    dev = next(den.parameters()).device
    n = int(cfg.reference_fit_batch)
    frozen = [(p, p.requires_grad) for m in (den, hyper) for p in m.parameters()]
    for p, _ in frozen:
        p.requires_grad_(False)
    try:
        with torch.no_grad():
            a0, b0 = hyper.factors(s_ref.reshape(1, -1).to(dev))
            tok, tmask = bundle.text_encoder.encode([str(text)])
        tok = torch.as_tensor(tok, dtype=torch.float32, device=dev).expand(n, -1, -1)
        tmask = torch.as_tensor(tmask, dtype=torch.bool, device=dev).expand(n, -1)
        z0 = z_ref.to(dev).unsqueeze(0).expand(n, *z_ref.shape)
        mask = torch.ones(z0.shape[:2], dtype=torch.bool, device=dev)
        a, b = a0.clone().requires_grad_(True), b0.clone().requires_grad_(True)
        opt = torch.optim.Adam([a, b], lr=float(cfg.reference_fit_lr))
        rng = np.random.default_rng(int(cfg.reference_fit_seed))
        levels = sampler.timesteps.cpu().numpy()
        if cfg.fit_draw_levels() < len(levels):  # reference_fit_noisiest: the noisiest of them only
            levels = np.sort(levels)[::-1][: cfg.fit_draw_levels()].copy()
        schedule, losses = sampler.schedule, []
        prior = float(cfg.reference_fit_prior)
        scale = (a0.pow(2).sum() + b0.pow(2).sum()).clamp_min(1e-12)
        with torch.enable_grad():
            for _ in range(int(cfg.reference_fit_steps)):
                t = torch.from_numpy(rng.choice(levels, size=n)).long().to(dev)
                noise = torch.from_numpy(rng.standard_normal(tuple(z0.shape)).astype(np.float32)).to(dev)
                z_t, target = schedule.add_noise(z0, noise, t), schedule.training_target(z0, noise, t)
                phi = den.film_inputs(den.time_embedding(t))
                pred = den(z_t, t, tok, tmask, mask, film=den.film_from_phi(phi) + hyper.factor_delta(a, b, phi))
                loss = (pred - target).pow(2).mean()
                if prior:
                    loss = loss + prior * ((a - a0).pow(2).sum() + (b - b0).pow(2).sum()) / scale
                opt.zero_grad()
                loss.backward()
                opt.step()
                losses.append(float(loss.detach()))
    finally:
        for p, flag in frozen:
            p.requires_grad_(flag)
    return a.detach(), b.detach(), losses


def fit_prompt(sampler_cfg, caption: str | None) -> str:
    """The text a reference is fitted under: its caption with ``reference_fit_prompt="caption"`` (when it has
    one), else the empty prompt."""
    return (caption or "") if sampler_cfg.reference_fit_prompt == "caption" else ""


def reference_film_tables(bundle, sampler, latents: Sequence[torch.Tensor], embeddings: torch.Tensor,
                          captions: Sequence[str | None] | None = None) -> torch.Tensor:
    """FiLM tables ``[N, K, F, 2W]`` from factors fitted to each reference alone: ``latents`` are their VAE-mean
    latents ``[T'_i, J, D]`` (unpadded), ``embeddings [N, S]`` their f_θ embeddings (the fit's start),
    ``captions`` their captions where known (read with ``reference_fit_prompt="caption"``)."""
    captions = list(captions) if captions is not None else [None] * len(latents)
    if not len(latents) == embeddings.shape[0] == len(captions):
        raise ValueError(f"reference fit: {len(latents)} references for {embeddings.shape[0]} embeddings and "
                         f"{len(captions)} captions")
    dev = next(bundle.denoiser.parameters()).device
    tables = []
    for z, s, caption in zip(latents, embeddings, captions):
        a, b, _ = fit_reference_factors(bundle, sampler, z, s, fit_prompt(sampler.cfg, caption))
        with torch.no_grad():
            tables.append(bundle.hyperlora.factor_table(a, b, bundle.denoiser, sampler.timesteps.to(dev)))
    return torch.cat(tables, dim=0)
