"""``hyperlora augment`` / ``transfer`` / ``eval``: the batch jobs of ``jobs/``, run from the command line.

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
    from jobs.augment import main

    raise typer.Exit(main(list(ctx.args)))


@app.command(context_settings=_PASS_THROUGH, add_help_option=False)
def transfer(ctx: typer.Context) -> None:
    """Restyle a clip library by DDIM inversion → Parquet shards (flags as jobs/transfer.py; --help)."""
    from jobs.transfer import main

    raise typer.Exit(main(list(ctx.args)))


@app.command("eval", context_settings=_PASS_THROUGH, add_help_option=False)
def eval_(ctx: typer.Context) -> None:
    """The paper's evaluation protocol on the embedded corpus → report.md, report.json, plot (flags as jobs/eval.py)."""
    from jobs.eval import main

    raise typer.Exit(main(list(ctx.args)))
