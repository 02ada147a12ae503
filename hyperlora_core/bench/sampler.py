"""Sampler figures (issue "Performance" 1, 2, 4): stylized vs unstylized cost, style guidance, FLOPs.

Inputs are synthetic at the model's real shapes (random latents, text tokens and style embeddings):
timing does not depend on their values, and the SALAD-size config has no shipped weights here.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import torch
from torch.utils.flop_counter import FlopCounterMode

from ..diffusion import SamplerConfig
from ..diffusion.generate import latent_shape, make_sampler as make_sampler_with_vae
from ..diffusion.sampler import StylizedSampler
from ..diffusion.schedule import DDIMSchedule
from ..models.bundle import ModelBundle
from ..models.config import ModelConfig
from ..weights import EMBEDDED_FOOT_LAMBDA, EMBEDDED_GUIDANCE_LAMBDA, EMBEDDED_GUIDANCE_SPACE
from .timing import emit, interleaved, paired_ratio, spread


@dataclass(frozen=True)
class SamplerBench:
    clips: int = 16
    frames: int = 196
    steps: int = 10
    reps: int = 5
    seed: int = 0


def load(model: str) -> ModelBundle:
    """``embedded``: the shipped bundle; ``salad``: the paper's sizes, random weights (timing only)."""
    if model == "embedded":
        from ..weights import load_embedded_bundle

        return load_embedded_bundle().eval()
    if model == "salad":
        return ModelBundle.create(ModelConfig.salad(), seed=0).eval()
    raise ValueError(f"bench model: expected 'embedded' or 'salad', found {model!r}")


class Inputs:
    """One batch of sampler inputs at the bundle's shapes."""

    def __init__(self, bundle: ModelBundle, b: SamplerBench):
        g = torch.Generator().manual_seed(b.seed)
        J, D = latent_shape(bundle)
        T = b.frames // 4
        tcfg = bundle.config.text_encoder
        self.B = b.clips
        self.z = torch.randn(b.clips, T, J, D, generator=g)
        self.lm = torch.ones(b.clips, T, dtype=torch.bool)
        self.tok = torch.randn(b.clips, tcfg.max_tokens, tcfg.dim, generator=g)
        self.tmask = torch.ones(b.clips, tcfg.max_tokens, dtype=torch.bool)
        self.utok = torch.randn(1, 2, tcfg.dim, generator=g)
        self.umask = torch.ones(1, 2, dtype=torch.bool)
        self.style = torch.nn.functional.normalize(torch.randn(b.clips, bundle.config.style_encoder.style_dim,
                                                               generator=g), dim=-1)


def make_sampler(bundle: ModelBundle, cfg: SamplerConfig) -> StylizedSampler:
    schedule = DDIMSchedule.from_config(bundle.config.diffusion, cfg.steps_offset)
    return StylizedSampler(bundle.denoiser, bundle.style_encoder, bundle.hyperlora, cfg=cfg, schedule=schedule)


def _run(sampler: StylizedSampler, x: Inputs, stylized: bool, film=None):
    kw = {"style": x.style, "has_style": torch.ones(x.B, dtype=torch.bool), "film": film} if stylized else {}
    return sampler.sample(x.z, x.lm, x.tok, x.tmask, x.utok, x.umask, **kw)


def reference_way_forwards(bundle: ModelBundle, sampler: StylizedSampler, x: Inputs) -> None:
    """The reference's way: the stylized FiLM recomputed from the style embedding at every step for every sample."""
    net, hyper = bundle.denoiser, bundle.hyperlora
    with torch.no_grad():
        for t in sampler.timesteps.tolist():
            tt = torch.full((x.B,), t, dtype=torch.long)
            film = hyper.stylized_film(x.style, tt, net)
            net(x.z, tt, x.tok, x.tmask, x.lm, film=film)


def table_forwards(bundle: ModelBundle, sampler: StylizedSampler, x: Inputs, tables: torch.Tensor) -> None:
    """Ours: the same forwards reading the per-step FiLM tables computed once per reference."""
    net = bundle.denoiser
    with torch.no_grad():
        for k, t in enumerate(sampler.timesteps.tolist()):
            net(x.z, torch.full((x.B,), t, dtype=torch.long), x.tok, x.tmask, x.lm, film=tables[:, k])


def matmul_peak(n: int = 1024, reps: int = 5) -> float:
    """Achieved FLOP/s of an n×n float32 matmul with this process's torch threads (the machine's practical peak)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(2):
        a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best


def count_flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def run(model: str = "embedded", b: SamplerBench = SamplerBench()) -> list[dict]:
    torch.manual_seed(b.seed)
    bundle = load(model)
    x = Inputs(bundle, b)
    plain_cfg = SamplerConfig(steps=b.steps, w_text=3.0, w_style=2.0, style_guidance=False)
    guided_cfg = dataclasses.replace(plain_cfg, style_guidance=True, guidance_lambda=0.75)
    plain, guided = make_sampler(bundle, plain_cfg), make_sampler(bundle, guided_cfg)
    # The embedded augment job's guidance (hyperlora_core/weights): its style guidance and foot-contact guidance;
    # the foot guidance (and motion-space style guidance) need the VAE, which generate.make_sampler passes.
    defaults = make_sampler_with_vae(bundle, dataclasses.replace(
        guided_cfg, guidance_space=EMBEDDED_GUIDANCE_SPACE, guidance_lambda=EMBEDDED_GUIDANCE_LAMBDA,
        foot_lambda=EMBEDDED_FOOT_LAMBDA))
    tables = plain.film_tables(x.style)
    # The same number of denoiser rows unstylized: 3B/2 clips give the 3B rows of B stylized clips.
    x_rows = Inputs(bundle, dataclasses.replace(b, clips=3 * b.clips // 2))
    ctx = {"model": model, "clips": b.clips, "frames": b.frames, "steps": b.steps, "reps": b.reps,
           "threads": torch.get_num_threads()}
    rows = []

    # Each figure interleaves only its own two variants: with six in one cycle, a variant's time depended
    # on which one ran before it (measured: 1.095 vs 1.00 for the same pair at the SALAD size).
    stylized = lambda: _run(plain, x, True, tables)  # noqa: E731
    same = interleaved({"unstylized_same_rows": lambda: _run(plain, x_rows, False), "stylized": stylized}, reps=b.reps)
    batch = interleaved({"unstylized": lambda: _run(plain, x, False), "stylized": stylized}, reps=b.reps)
    guide = interleaved({"stylized": stylized, "guided": lambda: _run(guided, x, True, tables)}, reps=b.reps)
    embedded = interleaved({"stylized": stylized, "embedded_guidance": lambda: _run(defaults, x, True, tables)},
                           reps=b.reps)
    ref = interleaved({"reference_way": lambda: reference_way_forwards(bundle, plain, x),
                       "tables": lambda: table_forwards(bundle, plain, x, tables)}, reps=b.reps)
    rows.append(emit("stylized_per_row_over_unstylized", **ctx, goal="<= 1.02",
                     ratio=paired_ratio(same["stylized"], same["unstylized_same_rows"], 3 * b.clips, 2 * x_rows.B),
                     ratio_batch_of_b=paired_ratio(batch["stylized"], batch["unstylized"], 3 * b.clips, 2 * b.clips),
                     note=f"same denoiser rows per step: {b.clips} stylized clips (3-way CFG, {3 * b.clips} rows) vs "
                          f"{x_rows.B} unstylized ({2 * x_rows.B} rows); ratio_batch_of_b compares with {b.clips} "
                          f"unstylized clips ({2 * b.clips} rows)"))
    rows.append(emit("stylized_batch_over_unstylized_batch", **ctx, ratio=paired_ratio(batch["stylized"], batch["unstylized"]),
                     seconds={k: round(spread(v)["median"], 4) for k, v in {**batch, **guide, **ref}.items()}))
    rows.append(emit("guided_over_unguided", **ctx, goal="<= 1.05", ratio=paired_ratio(guide["guided"], guide["stylized"])))
    rows.append(emit("embedded_guidance_over_unguided", **ctx, ratio=paired_ratio(embedded["embedded_guidance"],
                                                                                embedded["stylized"]),
                     note=f"the embedded augment job's guidance ({EMBEDDED_GUIDANCE_SPACE}-space style guidance λ "
                          f"{EMBEDDED_GUIDANCE_LAMBDA:g}, foot-contact guidance λ {EMBEDDED_FOOT_LAMBDA:g}: one VAE decode "
                          "per step and its backward for the feet) over none"))
    rows.append(emit("reference_way_over_tables", **ctx, ratio=paired_ratio(ref["reference_way"], ref["tables"]),
                     note="per-step low-rank update recomputed per sample vs FiLM tables computed once: our speed-up"))

    flops = count_flops(lambda: _run(plain, x, True, tables))
    guided_flops = count_flops(lambda: _run(guided, x, True, tables))
    peak = matmul_peak()
    achieved = flops / spread(batch["stylized"])["median"]
    rows.append(emit("flops_per_clip", **ctx, stylized=flops / b.clips, guided=guided_flops / b.clips,
                     per_step_per_clip=flops / b.clips / b.steps))
    rows.append(emit("achieved_over_matmul_peak", **ctx, goal=">= 0.30 (SALAD size)", ratio=round(achieved / peak, 4),
                     achieved_gflops=round(achieved / 1e9, 2), matmul_peak_gflops=round(peak / 1e9, 2)))
    return rows
