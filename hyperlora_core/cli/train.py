"""``hyperlora train``: the same run as ``jobs/train.py``, from the command line."""
from __future__ import annotations

import json
from pathlib import Path

import typer

from . import app


@app.command(epilog="Examples: hyperlora train --recipe embedded · hyperlora train --recipe embedded --scale 0.05 --out /tmp/quick")
def train(
    recipe: str = typer.Option("embedded", help="training recipe"),
    corpus: Path = typer.Option(Path("out/corpus"), help="embedded corpus directory (written when missing)"),
    runs: Path = typer.Option(None, help="checkpoint directory (default: out/train/<recipe>)"),
    out: Path = typer.Option(None, help="bundle directory (default: <runs>/bundle)"),
    scale: float = typer.Option(1.0, min=0.0, help="multiply every stage's step count (quick runs)"),
) -> None:
    """Train the backbone and the HyperLoRA adapter; resumes from the last checkpoint of each stage."""
    from ..training.recipe import RECIPES
    from ..training.run import train_and_report

    if recipe not in RECIPES:
        raise typer.BadParameter(f"unknown recipe {recipe!r}; known: {', '.join(sorted(RECIPES))}")
    chosen = RECIPES[recipe] if scale == 1.0 else RECIPES[recipe].scaled(scale)
    runs = runs or Path("out/train") / chosen.name
    report = train_and_report(chosen, corpus, runs, out or runs / "bundle", log=lambda line: typer.echo(line),
                              scale=scale)
    typer.echo(json.dumps(report, indent=1))
