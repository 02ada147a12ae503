"""``hyperlora export``: a run's clips as a HumanML3D folder, per-clip .npz files or per-clip BVH files.

    hyperlora export out/augment out/augment_hml3d                  # drop-in HumanML3D layout
    hyperlora export out/augment out/augment_npz --format npz
    hyperlora export out/augment out/augment_bvh --format bvh       # one .bvh per clip, SMPL-22 skeleton
    hyperlora validate out/augment_hml3d --kind humanml3d --split all
"""
from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command()
def export(
    out: str = typer.Argument(..., help="pipeline output (folder or fsspec URL with shards/)"),
    directory: Path = typer.Argument(..., help="folder to write"),
    fmt: str = typer.Option("humanml3d", "--format", help="humanml3d | npz | bvh"),
) -> None:
    """Write every clip of a run for tools that do not read Parquet (file names = clip names, see mapping.csv)."""
    from ..errors import InputError
    from ..pipeline.export import export_run

    try:
        report = export_run(out, directory, fmt)
    except InputError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
    typer.echo(report.summary())
