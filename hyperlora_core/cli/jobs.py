"""``hyperlora augment`` / ``transfer`` / ``eval``: the batch jobs (the same code as ``jobs/*.py``) from the command line.

They take exactly the flags of ``python jobs/augment.py`` / ``transfer.py`` / ``eval.py`` (``--config``,
``--out``, ``--prompts N``, ``--sampler.w_text X``, ...), listed by ``--help`` with the job's examples,
and run the same code on a local Ray, or on the cluster named by ``--ray-address`` / ``RAY_ADDRESS``.
"""
from __future__ import annotations

import argparse

from ..eval.run import _parser as eval_parser
from ..pipeline.config import AugmentConfig, TransferConfig
from ..pipeline.config_io import add_config_flags
from ..pipeline.entry import USAGE
from .flags import job_command


def _job_parser(cls) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=USAGE[cls])
    return add_config_flags(parser, cls)


def _run_job(cls):
    def run(argv: list[str]) -> int:
        from ..pipeline.entry import main_for

        return main_for(cls, argv)
    return run


def _run_eval(argv: list[str]) -> int:
    from ..eval.run import main

    return main(argv)


job_command("augment", _job_parser(AugmentConfig), _run_job(AugmentConfig),
            "Every prompt × every style reference × k variants → Parquet shards (the flags of jobs/augment.py).")
job_command("transfer", _job_parser(TransferConfig), _run_job(TransferConfig),
            "Restyle a clip library by DDIM inversion → Parquet shards (the flags of jobs/transfer.py).")
job_command("eval", eval_parser(), _run_eval,
            "The paper's evaluation protocol on the embedded corpus → report.md, report.json, plot (jobs/eval.py).")
