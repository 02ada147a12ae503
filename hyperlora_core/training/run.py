"""Train from a recipe, save the bundle, and measure what it does: shared by ``jobs/train.py`` and the CLI."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from ..data.corpus import write_corpus
from ..diffusion.config import SamplerConfig
from ..weights import (EMBEDDED_FOOT_LAMBDA, EMBEDDED_GUIDANCE_LAMBDA, EMBEDDED_GUIDANCE_SPACE, EMBEDDED_W_STYLE,
                       EMBEDDED_W_TEXT)
from ..fileio import write_text
from .recipe import Recipe, run_recipe
from .report import generation_quality, style_strip, vae_reconstruction_error


STRIP_SAMPLER = SamplerConfig(steps=50, w_text=EMBEDDED_W_TEXT, w_style=EMBEDDED_W_STYLE, foot_lambda=EMBEDDED_FOOT_LAMBDA,
                              guidance_space=EMBEDDED_GUIDANCE_SPACE, guidance_lambda=EMBEDDED_GUIDANCE_LAMBDA)


def train_and_report(recipe: Recipe, corpus: Path, runs: Path, out: Path,
                     log: Callable[[str], None] = print, vae_from=None, backbone_from=None) -> dict:
    """Write the corpus if missing, run every stage (resuming), save the bundle to ``out``, and return
    (and write to ``out/training_report.json``) the timings, final losses, VAE error and style strip.
    ``vae_from`` (a ModelBundle) stands in for the VAE stage, ``backbone_from`` for the VAE and denoiser stages,
    see ``run_recipe``."""
    started = time.perf_counter()
    if not (corpus / "humanml3d").is_dir():
        log(f"writing the embedded corpus to {corpus}")
        write_corpus(corpus)
    bundle, history = run_recipe(recipe, corpus, runs, log, vae_from=vae_from, backbone_from=backbone_from)
    content_hash = bundle.save(out)
    report = {
        "recipe": recipe.name,
        "bundle": str(out),
        "content_hash": content_hash,
        "seconds": round(time.perf_counter() - started, 1),
        "stage_seconds": {k: round(v, 1) for k, v in history["seconds"].items()},
        "final_losses": {k: history[k][-1] if history[k] else None for k in ("vae", "denoiser", "adapter")},
        **{key: history[key] for key in ("vae_from", "backbone_from") if key in history},
        "vae_reconstruction": vae_reconstruction_error(bundle, corpus / "humanml3d"),
        # The strip samples the way the bundle ships (its own CFG weights), not with the paper's 7.5 / 1.5.
        "style_strip": {**style_strip(bundle, corpus / "100style", out / "style_strip.png", cfg=STRIP_SAMPLER),
                        "sampler": {k: getattr(STRIP_SAMPLER, k) for k in ("w_text", "w_style", "steps",
                                                                          "guidance_lambda", "foot_lambda",
                                                                          "guidance_space")}},
        "generation": generation_quality(bundle, corpus),
    }
    write_text(out / "training_report.json", json.dumps(report, indent=1))
    write_text(out / "loss_history.json", json.dumps(history, indent=1))
    return report
