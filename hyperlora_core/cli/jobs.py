"""``hyperlora augment`` / ``transfer`` / ``eval``: the batch jobs (the same code as ``jobs/*.py``) from the command line.

They take exactly the flags of ``python jobs/augment.py`` / ``python jobs/transfer.py`` (``--config``,
``--out``, ``--prompts N``, ...; ``--help`` lists them) and run the same code on a local Ray, or on
the cluster named by ``--ray-address`` / ``RAY_ADDRESS``.
"""
from __future__ import annotations

import typer

from . import app

_PASS_THROUGH = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []}


@app.command(context_settings=_PASS_THROUGH, add_help_option=False)
def augment(ctx: typer.Context) -> None:
    """Every prompt × every style reference × k variants → Parquet shards (flags as jobs/augment.py; --help)."""
    from ..pipeline.config import AugmentConfig
    from ..pipeline.entry import main_for

    raise typer.Exit(main_for(AugmentConfig, list(ctx.args)))


@app.command(context_settings=_PASS_THROUGH, add_help_option=False)
def transfer(ctx: typer.Context) -> None:
    """Restyle a clip library by DDIM inversion → Parquet shards (flags as jobs/transfer.py; --help)."""
    from ..pipeline.config import TransferConfig
    from ..pipeline.entry import main_for

    raise typer.Exit(main_for(TransferConfig, list(ctx.args)))


@app.command("eval", context_settings=_PASS_THROUGH, add_help_option=False)
def eval_(ctx: typer.Context) -> None:
    """The paper's evaluation protocol on the embedded corpus → report.md, report.json, plot (flags as jobs/eval.py)."""
    from ..eval.run import main

    raise typer.Exit(main(list(ctx.args)))
