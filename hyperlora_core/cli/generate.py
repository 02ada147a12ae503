"""``hyperlora generate``: sample a prompt under style references with a model bundle, save and draw them."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from . import app
from ..fileio import atomic_write, npy_bytes


@app.command(epilog='Example: hyperlora generate --prompt "a person jogs in a circle" --style Zombie --style Old')
def generate(
    prompt: str = typer.Option("a person walks forward.", help="what the person does"),
    style: list[str] = typer.Option(["Crouched", "ArmsAboveHead", "Zombie"], help="style names (repeat the option)"),
    corpus: Path = typer.Option(Path("out/corpus"), help="corpus with a 100style/ folder of style references"),
    bundle: Path = typer.Option(None, help="model bundle directory (default: the shipped embedded weights)"),
    out: Path = typer.Option(Path("out/samples"), help="where .npy clips and PNG strips go"),
    frames: int = typer.Option(120, min=40, max=196, help="clip length in frames (20 fps)"),
    steps: int = typer.Option(50, min=1, help="DDIM steps"),
    seed: int = typer.Option(0, help="noise seed (the same for every style, so rows differ by style alone)"),
) -> None:
    """Generate one clip per style (plus an unstylized one) for PROMPT."""
    from ..data import Style100, safe_name
    from ..errors import InputError
    from ..diffusion.config import SamplerConfig
    from ..diffusion.generate import generate as run
    from ..models.bundle import ModelBundle
    from ..motion import clip_metrics
    from ..training.report import style_references
    from ..viz import render_strip
    from ..weights import load_embedded_bundle

    try:
        refs = list(style_references(Style100(corpus / "100style"), style).values())
    except InputError as exc:
        raise typer.BadParameter(str(exc)) from None
    models = ModelBundle.load(bundle) if bundle else load_embedded_bundle()
    names = ["no_style", *style]
    result = run(models, [prompt] * len(names), [None, *refs], [frames] * len(names), [seed] * len(names),
                 SamplerConfig(steps=steps))
    out.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(names):
        stem = out / safe_name(f"{seed}_{name}")
        atomic_write(stem.with_suffix(".joints.npy"), npy_bytes(result.joints[k]))
        atomic_write(stem.with_suffix(".features.npy"), npy_bytes(result.features[k]))
        render_strip(result.joints[k], stem.with_suffix(".png"))
        fsr = clip_metrics(result.joints[k])["foot_skating_ratio"]
        sim = "" if k == 0 else f", style cosine {float(np.dot(result.style_embeddings[k], result.generated_style_embeddings[k])):.3f}"
        typer.echo(f"{name}: {stem.with_suffix('.png')} (foot skating {fsr:.3f}{sim})")
