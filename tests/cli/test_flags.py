"""A job's argparse flags shown through typer: every kind of flag reaches the job spelled as it parses it."""
from __future__ import annotations

import argparse

import typer
from typer.testing import CliRunner

from hyperlora_core.cli import _register, app
from hyperlora_core.cli.flags import job_command

_register()
runner = CliRunner()


def _app_with(parser: argparse.ArgumentParser, seen: list) -> typer.Typer:
    target = typer.Typer()

    @target.callback()
    def _root() -> None:
        """group mode"""

    job_command("demo", parser, lambda argv: seen.append(argv) or 3, "A demo job.", target=target)
    return target


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Demo.\n\n    python jobs/demo.py --steps 4   # an example\n")
    p.add_argument("--steps", type=int, help="DDIM steps (100%% of them)")
    p.add_argument("--w-text", type=float)
    p.add_argument("--out", default="x")
    p.add_argument("--sampler.w_style", "--sampler.w-style", dest="sampler.w_style", metavar="VALUE")
    p.add_argument("--small", action="store_true")
    p.add_argument("--features", action=argparse.BooleanOptionalAction)
    return p


def test_typed_flags_reach_the_job_as_its_own_argv_and_untyped_ones_stay_out():
    seen: list = []
    target = _app_with(_parser(), seen)
    result = runner.invoke(target, ["demo", "--steps", "4", "--sampler.w-style", "2.5", "--small", "--no-features"])
    assert result.exit_code == 3, result.output
    assert seen == [["--steps", "4", "--sampler.w_style", "2.5", "--small", "--no-features"]]
    runner.invoke(target, ["demo", "--features", "--w-text", "1.5"])
    assert seen[-1] == ["--w-text", "1.5", "--features"]


def test_a_bad_value_or_unknown_flag_is_refused_before_the_job_runs():
    seen: list = []
    target = _app_with(_parser(), seen)
    assert runner.invoke(target, ["demo", "--steps", "four"]).exit_code == 2
    assert runner.invoke(target, ["demo", "--stepz", "4"]).exit_code == 2
    assert seen == []


def test_help_lists_the_flags_and_the_example_spelled_as_the_command():
    result = runner.invoke(_app_with(_parser(), []), ["demo", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "--sampler.w_style" in result.output and "100% of them" in result.output
    assert "hyperlora demo --steps 4   # an example" in result.output


def test_the_eval_command_shows_its_flags_and_examples_through_typer():
    result = runner.invoke(app, ["eval", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "eval [OPTIONS]" in result.output and "usage: " not in result.output, "typer's help, not argparse's"
    for flag in ("--prompts", "--weights-nosupcon", "--foot-lambda", "--small-models"):
        assert flag in result.output
    assert "hyperlora eval --prompts 16 --steps 10" in result.output


def test_every_command_shows_an_example_in_its_help():
    commands = ["augment", "transfer", "eval", "inspect", "validate", "report", "render", "corpus", "train",
                "generate", "import-reference", "bench"]
    for name in commands:
        result = runner.invoke(app, [name, "--help"], env={"COLUMNS": "300"})
        assert result.exit_code == 0, (name, result.output)
        assert f"hyperlora {name} " in result.output.split("Options")[-1], f"{name} --help shows no example"
