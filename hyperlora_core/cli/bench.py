"""``hyperlora bench``: the benchmarks of docs/performance.md, one JSON line per figure."""
from __future__ import annotations

import typer

from . import app

SUITES = ("sampler", "salad", "pipeline", "estimate")


@app.command(epilog="Examples: hyperlora bench --only sampler · hyperlora bench --only pipeline --prompts 16 --styles 13")
def bench(
    only: str = typer.Option(",".join(SUITES), help=f"comma-separated suites: {', '.join(SUITES)}"),
    clips: int = typer.Option(16, min=1, help="sampler suites: clips per batch"),
    frames: int = typer.Option(196, min=8, help="sampler suites: frames per clip"),
    steps: int = typer.Option(10, min=1, help="sampler suites: DDIM steps"),
    reps: int = typer.Option(5, min=1, help="sampler suites: interleaved repetitions"),
    prompts: int = typer.Option(16, min=1, help="pipeline suite: prompts"),
    styles: int = typer.Option(13, min=1, help="pipeline suite: style references (prompts × styles clips)"),
) -> None:
    """Measure and print: stylized vs unstylized cost, style guidance, FLOPs, Ray vs in-process, growth, memory.

    Timings are ratios of variants interleaved in one run; run on a quiet machine and say which.
    """
    chosen = [s.strip() for s in only.split(",") if s.strip()]
    unknown = sorted(set(chosen) - set(SUITES))
    if unknown:
        typer.echo(f"error: --only: unknown suite(s) {', '.join(unknown)}; expected some of {', '.join(SUITES)}", err=True)
        raise typer.Exit(2)
    from ..bench import estimate, pipeline, sampler

    for suite in chosen:
        if suite in ("sampler", "salad"):
            sampler.run("embedded" if suite == "sampler" else "salad",
                        sampler.SamplerBench(clips=clips, frames=frames, steps=steps, reps=reps))
        elif suite == "pipeline":
            pipeline.run(pipeline.PipelineBench(prompts=prompts, styles=styles))
        else:
            estimate.run()
