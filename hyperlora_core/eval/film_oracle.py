"""The FiLM oracle: can the FiLM path carry a style the adapter never trained on, if it is handed the best update?
(docs/fidelity.md, "Where an unseen style is lost")

The linear-f_ψ probe (eval/film_probe.py) says the trained styles' FiLM updates do not span a held-out style. This
asks whether any update of the adapter's form would. It fits on the style's own clips, so it is for validation
styles, never unseen ones. Two oracles are fitted by Adam on the adapter's own loss (the stylized denoiser's MSE
against its target) over the style's clips other than the measured walks:

- ``embedding``: one free unit embedding s* through the bundle's frozen f_ψ (is the style in f_ψ's image?);
- ``factors``: free rank-r factors A, B for every FiLM generator, f_ψ bypassed (can the FiLM path carry it?).

Both start from f_ψ at the first fit clip's embedding. Then the ladder's teacher-forced x̂0 at ``t`` on the measured
walks: the effect of the style's statistic against the Neutral walks' unadapted x̂0, as a ratio to the corpus's
effect, beside no update and f_ψ's own update from a reference (the next measured walk, as on the ladder).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..diffusion.config import SamplerConfig
from ..diffusion.generate import encode_motion, encode_style_refs, generate, make_sampler
from ..diffusion.sampler import lengths_to_mask
from ..diffusion.schedule import DDIMSchedule
from ..motion.style_stats import STYLE_STATISTIC
from ..training.losses import masked_mse
from ..training.stages import diffusion_inputs
from .film_probe import x0_statistic
from .ladder import _caption, _cut, _stat

__all__ = ["OracleConfig", "film_oracle", "film_oracle_markdown"]

Clip = tuple[np.ndarray, str]  # denormalised (T, 263) features and the content code (its caption)


@dataclass(frozen=True)
class OracleConfig:
    steps: int = 300
    batch: int = 8
    t: int = 800  # the noise level of the measured x̂0
    frames: int = 120  # every clip is cut to this many frames (the ladder's length)
    lr_embedding: float = 1e-2
    lr_factors: float = 1e-3
    seed: int = 0
    reference_fit_steps: int = 300  # the sampled rows' third: factors fitted to each walk's reference (the sampler's mode)


def film_oracle(bundle, style: str, fit: Sequence[Clip], measured: Sequence[Clip], neutral: Sequence[Clip],
                cfg: OracleConfig = OracleConfig(), log: Callable[[str], None] = print,
                sampler: SamplerConfig | None = None) -> dict:
    """See the module docstring. With ``sampler``, also full samples of the measured walks' captions (their
    lengths, seeds 0..n-1) under f_ψ's update and under the free factors, each against the unstylized sample of
    the same prompt and seed (the ladder's sampled rungs)."""
    if not fit or len(measured) < 2 or not neutral:
        raise ValueError(f"film_oracle: {style} needs clips to fit, two or more walks to measure and Neutral walks "
                         f"(found {len(fit)}, {len(measured)}, {len(neutral)})")
    fit, measured, neutral = ([(_cut(f, cfg.frames), c) for f, c in clips] for clips in (fit, measured, neutral))
    den, hyper = bundle.denoiser, bundle.hyperlora
    for m in (bundle.vae, den, bundle.style_encoder, hyper):
        m.requires_grad_(False)
    schedule = DDIMSchedule.from_config(bundle.config.diffusion)
    stat = STYLE_STATISTIC[style]
    z_fit, len_fit = encode_motion(bundle, [f for f, _ in fit], what="oracle clip")
    m_fit = lengths_to_mask(len_fit, z_fit.shape[1])
    tok_fit, tmask_fit = bundle.text_encoder.encode([_caption(c) for _, c in fit])

    def train(update: Callable[[torch.Tensor], torch.Tensor], params: list[torch.Tensor], lr: float,
              name: str) -> list[float]:
        opt = torch.optim.Adam(params, lr=lr)
        rng = np.random.default_rng(cfg.seed)
        started, losses = time.perf_counter(), []
        for step in range(cfg.steps):
            idx = torch.from_numpy(rng.choice(len(fit), size=min(cfg.batch, len(fit)), replace=False))
            t, z_t, target = diffusion_inputs(schedule, z_fit[idx], rng)
            phi = den.film_inputs(den.time_embedding(t))
            pred = den(z_t, t, tok_fit[idx], tmask_fit[idx], m_fit[idx], film=den.film_from_phi(phi) + update(phi))
            loss = masked_mse(pred, target, m_fit[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            if (step + 1) % 100 == 0:
                log(f"  [{name}] step {step + 1}/{cfg.steps} loss {losses[-1]:.4f} ({time.perf_counter() - started:.0f} s)")
        return losses

    with torch.no_grad():
        s0 = encode_style_refs(bundle, [fit[0][0]])
        a0, b0 = hyper.factors(s0)
    s_free = s0.clone().requires_grad_(True)
    a_free, b_free = a0.clone().requires_grad_(True), b0.clone().requires_grad_(True)

    def via_embedding(phi: torch.Tensor) -> torch.Tensor:
        return hyper.delta(F.normalize(s_free, dim=-1).expand(phi.shape[0], -1), phi)

    def via_factors(phi: torch.Tensor) -> torch.Tensor:
        return hyper.factor_delta(a_free, b_free, phi)

    loss_e = train(via_embedding, [s_free], cfg.lr_embedding, "embedding")
    loss_f = train(via_factors, [a_free, b_free], cfg.lr_factors, "factors")

    def x0_stat(clips: Sequence[Clip], update) -> float:
        return x0_statistic(bundle, schedule, [f for f, _ in clips], [_caption(c) for _, c in clips], stat, cfg.t,
                            cfg.seed, update)

    corpus = float(_stat(stat, [f for f, _ in measured]).mean() - _stat(stat, [f for f, _ in neutral]).mean())
    base = x0_stat(neutral, None)
    with torch.no_grad():
        refs = encode_style_refs(bundle, [measured[(i + 1) % len(measured)][0] for i in range(len(measured))])
    updates = {"none": None, "f_psi": lambda phi: hyper.delta(refs, phi), "embedding": via_embedding,
               "factors": via_factors}
    ratio = {k: (x0_stat(measured, u) - base) / corpus if corpus else float("nan") for k, u in updates.items()}
    cos = float(F.normalize(s_free.detach(), dim=-1)[0] @ s0[0])
    sampled = None
    if sampler is not None:
        texts = [_caption(c) for _, c in measured]
        lengths = [len(f) for f, _ in measured]
        seeds = list(range(len(measured)))
        refs_clips = [measured[(i + 1) % len(measured)][0] for i in range(len(measured))]
        with torch.no_grad():
            steps = make_sampler(bundle, sampler).timesteps
            tables = hyper.factor_table(a_free.detach(), b_free.detach(), den, steps).expand(len(measured), -1, -1, -1)
            plain = _stat(stat, generate(bundle, texts, None, lengths, seeds, sampler).features).mean()
            psi = _stat(stat, generate(bundle, texts, refs_clips, lengths, seeds, sampler).features).mean()
            free = _stat(stat, generate(bundle, texts, refs_clips, lengths, seeds, sampler, style_embeddings=refs,
                                        film_tables=tables).features).mean()
        sampled = {"f_psi": float((psi - plain) / corpus), "factors": float((free - plain) / corpus)}
        if cfg.reference_fit_steps:  # what a user gets from diffusion/reference_fit.py: one reference, its caption
            fitted = generate(bundle, texts, refs_clips, lengths, seeds,
                              dataclasses.replace(sampler, reference_fit_steps=cfg.reference_fit_steps),
                              style_captions=[texts[(i + 1) % len(measured)] for i in range(len(measured))])
            sampled["reference_fit"] = float((_stat(stat, fitted.features).mean() - plain) / corpus)
    return {"style": style, "sampled": sampled, "sampler": None if sampler is None else sampler.to_dict(),
            "reference_fit_steps": cfg.reference_fit_steps, "statistic": stat, "corpus_effect": corpus, "t": cfg.t,
            "steps": cfg.steps,
            "fit_clips": len(fit), "fit_contents": sorted({c for _, c in fit}), "measured_walks": len(measured),
            "ratio": ratio, "embedding_cosine_to_start": cos,
            "final_loss": {"embedding": loss_e[-1] if loss_e else None, "factors": loss_f[-1] if loss_f else None}}


def film_oracle_markdown(report: dict) -> str:
    q = report["ratio"]
    return "\n".join([
        f"| {report['style']}: {report['statistic']}, x̂0 at t {report['t']} | ratio to the corpus effect "
        f"({report['corpus_effect']:+.3f}) |", "|---|---|",
        f"| no update | {q['none']:+.2f} |", f"| f_ψ from a reference | {q['f_psi']:+.2f} |",
        f"| best embedding s* through f_ψ | {q['embedding']:+.2f} |", f"| free factors A, B | {q['factors']:+.2f} |",
        *([f"| sampled: f_ψ from a reference | {report['sampled']['f_psi']:+.2f} |",
           f"| sampled: free factors A, B | {report['sampled']['factors']:+.2f} |",
           *([f"| sampled: factors fitted to each walk's reference alone (sampler.reference_fit_steps "
              f"{report['reference_fit_steps']}) | {report['sampled']['reference_fit']:+.2f} |"]
             if "reference_fit" in report["sampled"] else [])] if report.get("sampled") else []),
        "", f"Fitted {report['steps']} Adam steps on {report['fit_clips']} clips of the style "
        f"({', '.join(report['fit_contents'])}), measured on {report['measured_walks']} other walks; s* ends at "
        f"cosine {report['embedding_cosine_to_start']:.2f} to the embedding it started from."]) + "\n"
