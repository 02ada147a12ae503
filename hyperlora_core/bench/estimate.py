"""The full HumanML3D × 100STYLE job on one H100 (issue "Performance" 7): an estimate from counted FLOPs.

FLOPs are counted by torch's ``FlopCounterMode`` on the SALAD-size models (one stylized 3-way-CFG batch,
style guidance on, then the VAE decode), per clip and step; the GPU time is FLOPs ÷ (peak × utilisation).
It is an **estimate** — no GPU was used — with the peak and the utilisation stated beside it.
"""
from __future__ import annotations

import torch

from ..diffusion import SamplerConfig
from .sampler import Inputs, SamplerBench, _run, count_flops, load, make_sampler
from .timing import emit

H100_BF16_DENSE = 989e12  # FLOP/s, H100 SXM dense BF16 tensor cores (NVIDIA's datasheet)
UTILISATION = 0.30  # assumed, as the issue asks for "at a stated utilisation"
HUMANML3D_PROMPTS = 44_970  # captions of HumanML3D (train + val + test), ≈ 45 k
STYLES = 100


def run(frames: tuple[int, ...] = (196, 140), steps: int = 50, clips: int = 2, variants: int = 1) -> list[dict]:
    bundle = load("salad")
    rows = []
    for f in frames:
        b = SamplerBench(clips=clips, frames=f, steps=2)
        x = Inputs(bundle, b)
        cfg = SamplerConfig(steps=2, w_text=7.5, w_style=1.5, style_guidance=True, guidance_lambda=0.75)
        sampler = make_sampler(bundle, cfg)
        tables = sampler.film_tables(x.style)
        per_step = count_flops(lambda: _run(sampler, x, True, tables)) / clips / 2
        with torch.no_grad():
            decode = count_flops(lambda: bundle.vae.decode(x.z)) / clips
        per_clip = per_step * steps + decode
        n_clips = HUMANML3D_PROMPTS * STYLES * variants
        total = per_clip * n_clips
        hours = total / (H100_BF16_DENSE * UTILISATION) / 3600
        rows.append(emit("full_job_h100_estimate", estimate=True, frames=f, steps=steps, clips=n_clips,
                         flops_per_clip=per_clip, flops_per_step_per_clip=per_step, decode_flops_per_clip=decode,
                         total_flops=total, h100_peak_flops=H100_BF16_DENSE, utilisation=UTILISATION,
                         h100_hours=round(hours, 2), goal="<= 3 H100-hours (k = 1, 50 steps)"))
    return rows


__all__ = ["run"]
