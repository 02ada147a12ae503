"""Style transfer by DDIM inversion (docs/design.md §4 "Transfer").

The source clip is encoded with the VAE mean, run *up* the deterministic DDIM schedule to noise
with the unconditional prediction (the paper's choice; ``cfg.inversion_condition = "text"`` uses the
source caption's conditional prediction instead, without CFG, which is known to make inversion
drift), and the standard stylized reverse process then runs from that noise under the target text
and style. The inversion visits the reverse process's levels, last step first, the model at each move
being evaluated at the level it starts from. By default (``start="reference"``, style-salad's
``_invert_source_motion``) the clean latent is taken as the sample at t_K = 0 and moved t_K → … → t_1
(K − 1 moves); ``start="clean"`` first moves it from the clean level (ᾱ = 1, labelled 0) to t_K, so
the inversion undoes the sampler's last step exactly (K moves).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from .config import SamplerConfig
from .constraints import MotionConstraints
from .generate import GenerationResult, _checked_sampler, encode_texts, encode_motion, run_from_noise
from .guidance import latent_frame_mask
from .sampler import lengths_to_mask
from .schedule import DDIMSchedule


@torch.no_grad()
def ddim_invert(denoiser, schedule: DDIMSchedule, z0: torch.Tensor, latent_mask: torch.Tensor,
                text: torch.Tensor, text_mask: torch.Tensor, steps: int, *,
                start: str = "reference", return_trajectory: bool = False):
    """Deterministic DDIM inversion of clean latents z0 [B, T', J, D] to the noise level of the first
    sampler timestep. ``text``/``text_mask`` are the conditioning for every row ([1 or B, L, E]; the
    encoding of "" for the unconditional prediction). The base (unstylized) FiLM is used.

    Returns z_T, or (z_T, [latent at each visited level, clean first]) with ``return_trajectory``.
    """
    dev = next(denoiser.parameters()).device
    z = z0.to(dev, torch.float32)
    B = z.shape[0]
    lm = latent_mask.to(dev, torch.bool)
    m = latent_frame_mask(lm, z)
    z = z * m
    tok = text.to(dev, torch.float32)
    tmask = text_mask.to(dev, torch.bool)
    if tok.shape[0] == 1 and B != 1:
        tok, tmask = tok.expand(B, -1, -1), tmask.expand(B, -1)
    traj = [z.clone()] if return_trajectory else None
    pairs = schedule.inversion_pairs(steps)
    if start == "reference":
        pairs = pairs[1:]  # the clean latent stands for the sample at t_K: no move clean -> t_K
    elif start != "clean":
        raise ValueError(f"ddim_invert: start must be 'reference' or 'clean', found {start!r}")
    for t_prev, t in pairs:
        label = schedule.model_timestep(t_prev)
        out = denoiser(z, torch.full((B,), label, dtype=torch.long, device=dev), tok, tmask, lm)
        v = schedule.output_to_v(z, out, label) * m
        z = schedule.inversion_step(z, v, t_prev, t) * m
        if traj is not None:
            traj.append(z.clone())
    return (z, traj) if return_trajectory else z


def transfer(bundle, sources: Sequence[np.ndarray], texts: Sequence[str], style_refs, cfg: SamplerConfig = SamplerConfig(),
             *, source_texts: Sequence[str] | None = None, style_embeddings=None, film_tables=None,
             style_mask=None, constraints: MotionConstraints | None = None, text_features=None,
             sampler=None) -> GenerationResult:
    """Restyle clips: invert each source (T, 263) (denormalised features; cut to a multiple of 4 frames)
    to noise, then sample under ``texts`` and ``style_refs`` (as in ``generate``). ``source_texts`` are
    needed only with ``cfg.inversion_condition == "text"``. The result keeps each source's length;
    its ``seeds`` are −1 (the start is the inverted source, not seeded noise). ``text_features``
    (precomputed target-text and "" encodings, see ``run_from_noise``) replaces the text encoder for
    the reverse process and, with ``inversion_condition == "uncond"``, for the inversion too.
    ``style_mask`` and ``sampler`` as in ``generate``.
    """
    B = len(sources)
    if len(texts) != B:
        raise ValueError(f"transfer: {B} sources, {len(texts)} texts")
    sampler = _checked_sampler(sampler, bundle, cfg)
    z0, lat_len = encode_motion(bundle, sources, what="source clip")
    lm = lengths_to_mask(lat_len, z0.shape[1])
    if cfg.inversion_condition == "text":
        if source_texts is None or len(source_texts) != B:
            raise ValueError("transfer: inversion_condition='text' needs one source text per source")
        tok, mask, _, _ = encode_texts(bundle, source_texts)
    elif text_features is not None:
        tok, mask = torch.as_tensor(text_features[2]).float(), torch.as_tensor(text_features[3]).bool()
    else:
        _, _, tok, mask = encode_texts(bundle, [""])
    z_T = ddim_invert(bundle.denoiser, sampler.schedule, z0, lm, tok, mask, cfg.steps, start=cfg.inversion_start)
    return run_from_noise(bundle, sampler, z_T, lat_len, list(texts), style_refs, [-1] * B,
                          style_embeddings=style_embeddings, film_tables=film_tables, style_mask=style_mask,
                          constraints=constraints, text_features=text_features)
