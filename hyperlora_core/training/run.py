"""Train from a recipe, save the bundle, and measure what it does: shared by ``jobs/train.py`` and the CLI."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable

from ..data.corpus import write_corpus
from ..weights import embedded_sampler
from ..fileio import write_text
from .recipe import Recipe, run_recipe
from .report import generation_quality, style_strip, vae_reconstruction_error


# The strip samples the way the embedded bundle ships (its own CFG rule and reference fit, hyperlora_core/weights),
# not with the paper's 7.5 / 1.5 and f_ψ alone: it is the picture a user judges the bundle by.
STRIP_SAMPLER = embedded_sampler(steps=50)


def strip_sampler(scale: float = 1.0):
    """STRIP_SAMPLER with its reference fit scaled like the recipe's steps (a quick run's strip stays quick)."""
    steps = STRIP_SAMPLER.reference_fit_steps
    return dataclasses.replace(STRIP_SAMPLER, reference_fit_steps=max(1, int(round(steps * scale))) if steps else 0)


def render_strip(bundle, corpus: Path, out: Path, scale: float = 1.0) -> dict:
    """Render ``out/style_strip.png`` for ``bundle`` and return its report entry (rows, cosines, the sampler)."""
    cfg = strip_sampler(scale)
    entry = style_strip(bundle, corpus / "100style", out / "style_strip.png", cfg=cfg)
    return {**entry, "sampler": dataclasses.asdict(cfg)}  # every field, so the strip can be redrawn from it


def restrip(bundle_dir: Path, corpus: Path, log: Callable[[str], None] = print) -> dict:
    """Re-render a saved bundle's style strip at the current STRIP_SAMPLER and rewrite the ``style_strip`` entry of
    its training_report.json (the weights and their hash do not change: the strip is not part of the hash)."""
    from ..models.bundle import ModelBundle

    bundle_dir = Path(bundle_dir)
    bundle = ModelBundle.load(bundle_dir)
    started = time.perf_counter()
    entry = render_strip(bundle, corpus, bundle_dir)
    report_path = bundle_dir / "training_report.json"
    report = json.loads(report_path.read_text()) if report_path.is_file() else {"bundle": str(bundle_dir)}
    report["style_strip"] = entry
    write_text(report_path, json.dumps(report, indent=1))
    log(f"style strip of {bundle_dir} re-rendered in {time.perf_counter() - started:.0f} s: {entry['png']}")
    return entry


def add_prototypes(bundle_dir: Path, corpus: Path, recipe: Recipe, log: Callable[[str], None] = print) -> dict:
    """Compute a saved bundle's style prototypes from ``recipe``'s training styles in ``corpus`` (as training now
    does at its end), save the bundle again with them, and record its new content hash in training_report.json.
    The weights are rewritten with the same bytes; only the prototypes file and the hash are new."""
    from ..models.bundle import ModelBundle
    from .prototypes import training_style_prototypes
    from .recipe import kept_out

    bundle_dir = Path(bundle_dir)
    bundle = ModelBundle.load(bundle_dir).eval()
    before = bundle.content_hash()
    bundle.style_prototypes = training_style_prototypes(bundle, Path(corpus) / "100style", kept_out(recipe, corpus),
                                                        log=log)
    after = bundle.save(bundle_dir)
    report_path = bundle_dir / "training_report.json"
    if report_path.is_file():
        report = json.loads(report_path.read_text())
        report["content_hash"] = after
        report["style_prototypes"] = {"added_to": before, "styles": list(bundle.style_prototypes.names),
                                      "threshold": bundle.style_prototypes.threshold,
                                      "quantile": bundle.style_prototypes.quantile}
        write_text(report_path, json.dumps(report, indent=1))
    log(f"{bundle_dir}: style prototypes added; content hash {before[:8]} -> {after[:8]}")
    return {"bundle": str(bundle_dir), "content_hash_before": before, "content_hash": after,
            "styles": len(bundle.style_prototypes.names), "threshold": bundle.style_prototypes.threshold}


def train_and_report(recipe: Recipe, corpus: Path, runs: Path, out: Path,
                     log: Callable[[str], None] = print, vae_from=None, backbone_from=None, scale: float = 1.0) -> dict:
    """Write the corpus if missing, run every stage (resuming), save the bundle to ``out``, and return
    (and write to ``out/training_report.json``) the timings, final losses, VAE error and style strip.
    ``vae_from`` (a ModelBundle) stands in for the VAE stage, ``backbone_from`` for the VAE and denoiser stages,
    see ``run_recipe``. ``scale`` is the factor the recipe's steps were scaled by; the strip's reference fit
    follows it."""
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
        "style_strip": render_strip(bundle, corpus, out, scale),
        "generation": generation_quality(bundle, corpus),
    }
    write_text(out / "training_report.json", json.dumps(report, indent=1))
    write_text(out / "loss_history.json", json.dumps(history, indent=1))
    return report
