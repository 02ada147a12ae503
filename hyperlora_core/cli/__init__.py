"""The ``hyperlora`` command line (typer). Each subcommand lives in its own module here."""
from __future__ import annotations

import typer

app = typer.Typer(
    name="hyperlora",
    help="Stylized text-to-motion datasets with HyperLoRA: augment, transfer, inspect, validate, export, report, bench, corpus, train, generate, render, import-reference.",
    no_args_is_help=True,
    add_completion=False,
)


@app.callback()
def _root() -> None:
    """Stylized text-to-motion datasets with HyperLoRA."""
    # A callback keeps typer in group mode even while only one command is registered.


def _register() -> None:
    # Imported for their side effect of adding commands to ``app``.
    from . import render  # noqa: F401
    from . import corpus  # noqa: F401
    from . import train  # noqa: F401
    from . import generate  # noqa: F401
    from . import inspect  # noqa: F401
    from . import bundle  # noqa: F401
    from . import export  # noqa: F401
    from . import jobs  # noqa: F401
    from . import report  # noqa: F401
    from . import bench  # noqa: F401


def main() -> None:
    """The console script: run the command, then leave without native teardown (see shutdown.py)."""
    from ..shutdown import run_then_exit

    _register()
    run_then_exit(app)
