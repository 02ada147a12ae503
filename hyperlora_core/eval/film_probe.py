"""The linear-f_ψ probe: would a hypernetwork that is a linear map of the embedding carry a held-out style?
(docs/fidelity.md, "Where an unseen style is lost: the encoder or the hypernetwork")

The encoder probe (eval/encoder_probe.py) asks whether f_θ's embedding carries a held-out style. This one asks
whether the step after it could use it. f_ψ maps s to a FiLM update Δ(s, t) (HyperLoRA.delta); a ridge
regression fitted on the trained styles' references maps s to Δ linearly instead, and both updates are tried
on the ladder's teacher-forced x̂0 at one noise level t (the ladder's rung 3). For each style with a defining
statistic, the effect against the Neutral clips' unadapted x̂0 is reported as a ratio to the corpus's effect,
for no update, f_ψ's and the linear one. If the linear map does no better than f_ψ on held-out styles, f_ψ's
non-linearity is not what loses them. What the trained styles' updates span is.
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from ..diffusion.generate import encode_style_refs
from ..diffusion.schedule import DDIMSchedule
from ..motion.style_stats import STYLE_STATISTIC
from .ladder import StyleClips, _caption, _cut, _decode, _latents, _noised, _stat

__all__ = ["linear_film_probe", "film_probe_markdown", "x0_statistic"]


@torch.no_grad()
def x0_statistic(bundle, schedule: DDIMSchedule, feats: Sequence[np.ndarray], texts: Sequence[str], stat: str,
                 t: int, seed: int, update: Callable[[torch.Tensor], torch.Tensor] | None) -> float:
    """The mean ``stat`` of the decoded teacher-forced x̂0 of ``feats`` noised to ``t`` (the ladder's rung 3), under
    the base FiLM plus ``update(φ(e_t))`` (``[N, F, 2W]``), or the unadapted denoiser when ``update`` is None."""
    den = bundle.denoiser
    z0, lat_len, lmask = _latents(bundle, list(feats))
    z_t = _noised(schedule, z0, t, seed)
    tt = torch.full((len(feats),), t, dtype=torch.long)
    tokens, tmask = bundle.text_encoder.encode(list(texts))
    phi = den.film_inputs(den.time_embedding(tt))
    film = None if update is None else den.film_from_phi(phi) + update(phi)
    v = schedule.output_to_v(z_t, den(z_t, tt, tokens, tmask, lmask, film=film), tt)
    x0 = schedule.predict_x0(z_t, v, tt) * lmask[:, :, None, None]
    return float(_stat(stat, _decode(bundle, x0, lat_len)).mean())


@torch.no_grad()
def linear_film_probe(bundle, styles: Sequence[StyleClips], neutral: StyleClips,
                      references: Mapping[str, Sequence[np.ndarray]], held_out: Sequence[str], t: int = 800,
                      clips: int = 6, frames: int = 120, seed: int = 0, ridge: float = 1e-2,
                      log: Callable[[str], None] = print) -> dict:
    """``references``: style -> reference clips, for the fit (every style not in ``held_out``) and for the rows'
    references (each clip's reference is the next one of its style, as on the ladder)."""
    held = set(held_out)
    den, hyper = bundle.denoiser, bundle.hyperlora
    schedule = DDIMSchedule.from_config(bundle.config.diffusion)
    phi = den.film_inputs(den.time_embedding(torch.full((1,), t, dtype=torch.long)))  # [1, W]

    def delta(s: torch.Tensor) -> torch.Tensor:
        return hyper.delta(s, phi.expand(s.shape[0], -1))

    xs, ds = [], []
    for style, refs in references.items():
        if style in held or not refs:
            continue
        s = encode_style_refs(bundle, [_cut(r, frames) for r in refs])
        xs.append(s.double().numpy())
        ds.append(delta(s).reshape(s.shape[0], -1).double().numpy())
    x = np.concatenate(xs)
    x = np.c_[x, np.ones(len(x))]
    w = np.linalg.solve(x.T @ x + ridge * np.eye(x.shape[1]), x.T @ np.concatenate(ds))

    def linear(s: torch.Tensor) -> torch.Tensor:
        out = np.c_[s.double().numpy(), np.ones(s.shape[0])] @ w
        return torch.as_tensor(out, dtype=torch.float32).reshape(s.shape[0], *delta(s[:1]).shape[1:])

    neu = [_cut(c, frames) for c in neutral.clips[:clips]]
    neu_texts = [_caption(c) for c in neutral.contents[:clips]]
    rows = []
    for sc in styles:
        stat = sc.statistic or STYLE_STATISTIC[sc.style]
        feats = [_cut(c, frames) for c in sc.clips[:clips]]
        texts = [_caption(c) for c in sc.contents[:clips]]
        refs = [_cut(sc.clips[(i + 1) % len(sc.clips)], frames) for i in range(len(feats))]
        corpus = float(_stat(stat, feats).mean() - _stat(stat, neu).mean())
        base = x0_statistic(bundle, schedule, neu, neu_texts, stat, t, seed, None)
        s = encode_style_refs(bundle, refs)
        updates = (("none", None), ("f_psi", delta(s)), ("linear", linear(s)))
        ratio = {name: (x0_statistic(bundle, schedule, feats, texts, stat, t, seed,
                                     None if upd is None else lambda _phi, u=upd: u) - base) / corpus
                 if corpus else float("nan") for name, upd in updates}
        rows.append({"style": sc.style, "held_out": sc.style in held, "statistic": stat, "corpus_effect": corpus,
                     "ratio": ratio})
        log(f"{sc.style:14s} {stat:17s} " + " ".join(f"{k} {v:+.2f}" for k, v in ratio.items()))
    rows.sort(key=lambda r: r["held_out"])
    return {"t": t, "clips": clips, "frames": frames, "ridge": ridge, "held_out": sorted(held), "rows": rows}


def film_probe_markdown(report: dict) -> str:
    lines = ["| style | statistic | no update | f_ψ | linear map of s |", "|---|---|---|---|---|"]
    for r in report["rows"]:
        tag = f"{r['style']} (held out)" if r["held_out"] else r["style"]
        q = r["ratio"]
        lines.append(f"| {tag} | {r['statistic']} | {q['none']:+.2f} | {q['f_psi']:+.2f} | {q['linear']:+.2f} |")
    lines += ["", f"Teacher-forced x̂0 at t {report['t']} ({report['clips']} walks a style, {report['frames']} "
              "frames), effect against the Neutral clips' unadapted x̂0 as a ratio to the corpus's effect. The "
              f"linear map is a ridge regression (λ {report['ridge']:g}) from the reference embedding to f_ψ's FiLM "
              "update, fitted on the styles the bundle trained on."]
    return "\n".join(lines) + "\n"
