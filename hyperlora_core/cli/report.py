"""``hyperlora report``: one self-contained HTML page about a run, to open in a browser.

    hyperlora report out/augment                          # writes out/augment/report.html
    hyperlora report s3://bucket/aug --html aug.html      # an output on a URL needs --html
"""
from __future__ import annotations

import typer

from . import app


@app.command(epilog="Example: hyperlora report out/augment  (then open out/augment/report.html in a browser)")
def report(
    out: str = typer.Argument(..., help="pipeline output (folder or fsspec URL with shards/)"),
    html: str = typer.Option(None, "--html", help="page to write (default: OUT/report.html; required when OUT "
                                                  "is a URL)"),
    clips: int = typer.Option(4, "--clips", min=0, help="animated previews per style"),
    size: int = typer.Option(160, "--size", min=32, help="preview size in pixels"),
    step: int = typer.Option(2, "--step", min=1, help="draw every STEP-th frame of a preview"),
) -> None:
    """Write one HTML page of a run: counts, manifest, previews per style, metric histograms, scorers, errors.

    The page embeds everything (GIFs as data URIs, SVG charts) and loads nothing from the network.
    Example: hyperlora report out/augment && xdg-open out/augment/report.html
    """
    from ..errors import InputError
    from ..viz.report import write_report

    try:
        path = write_report(out, html, per_style=clips, size=size, step=step)
    except InputError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"wrote {path}")
