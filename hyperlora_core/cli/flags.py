"""One parser, two front ends: a job's argparse flags as a typer command of the ``hyperlora`` CLI.

``jobs/augment.py``, ``jobs/transfer.py`` and ``jobs/eval.py`` parse their flags with argparse (they run
under ``ray job submit`` with no CLI installed). The CLI shows the same flags through typer, so
``hyperlora eval --help`` lists them like every other command, and hands what was typed back to the
job as an argv: the job's own parser stays the one place that checks and converts values.
"""
from __future__ import annotations

import argparse
import inspect
from typing import Callable, Optional

import typer

from . import app

_SCALARS = {int: int, float: float}


def _param_name(dest: str) -> str:
    return dest.replace(".", "__").replace("-", "_")


def _parameters(parser: argparse.ArgumentParser) -> list[tuple[inspect.Parameter, argparse.Action]]:
    params = []
    for action in parser._actions:  # argparse exposes no public listing of its actions
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        help_text = (action.help or "").replace("%%", "%")
        if isinstance(action, argparse.BooleanOptionalAction):
            positive = [o for o in action.option_strings if not o.startswith("--no-")]
            negative = [o for o in action.option_strings if o.startswith("--no-")]
            decl = "/".join([positive[0]] + negative[:1])
            option, hint = typer.Option(None, decl, help=help_text, show_default=False), Optional[bool]
        elif isinstance(action, argparse._StoreTrueAction):
            option, hint = typer.Option(False, *action.option_strings, help=help_text, show_default=False), bool
        else:
            kind = _SCALARS.get(action.type, str)
            option = typer.Option(None, *action.option_strings, help=help_text, metavar=action.metavar or kind.__name__.upper(),
                                  show_default=False)
            hint = Optional[kind]
        params.append((inspect.Parameter(_param_name(action.dest), inspect.Parameter.KEYWORD_ONLY,
                                         default=option, annotation=hint), action))
    return params


def _argv(values: dict, params: list[tuple[inspect.Parameter, argparse.Action]]) -> list[str]:
    """The flags that were typed, spelled as the job's parser reads them (unset options are left out)."""
    argv: list[str] = []
    for param, action in params:
        value = values.get(param.name)
        flag = action.option_strings[0]
        if isinstance(action, argparse.BooleanOptionalAction):
            if value is not None:
                argv.append(flag if value else "--no-" + flag[2:])
        elif isinstance(action, argparse._StoreTrueAction):
            if value:
                argv.append(flag)
        elif value is not None:
            argv += [flag, str(value)]
    return argv


def job_command(name: str, parser: argparse.ArgumentParser, run: Callable[[list[str]], int], summary: str,
                target: typer.Typer = app) -> None:
    """Register ``hyperlora NAME`` (on ``target``) with every flag of ``parser``; running it calls ``run(argv)``."""
    params = _parameters(parser)

    def command(**values) -> None:
        raise typer.Exit(run(_argv(values, params)))

    command.__signature__ = inspect.Signature([p for p, _ in params])
    command.__name__ = name.replace("-", "_")
    command.__doc__ = summary
    target.command(name=name, help=summary, epilog=_epilog(name, parser.description or ""))(command)


def _epilog(name: str, usage: str) -> str:
    """The job's usage text for typer, which folds single newlines: prose paragraphs joined, each example
    line its own paragraph, and ``python jobs/NAME.py`` examples spelled as this command."""
    paragraphs: list[str] = []
    for block in usage.strip().split("\n\n"):
        lines = [line for line in block.splitlines() if line.strip()]
        if lines and all(line.startswith("    ") for line in lines):
            for line in lines:
                text = line.strip()
                prefix = f"python jobs/{name}.py"
                paragraphs.append(f"hyperlora {name}{text[len(prefix):]}" if text.startswith(prefix) else text)
        elif lines:
            paragraphs.append(" ".join(line.strip() for line in lines))
    return "\n\n".join(paragraphs)
