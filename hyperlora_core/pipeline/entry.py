"""Command-line entry of the pipeline jobs (``jobs/augment.py``, ``jobs/transfer.py``, ``hyperlora augment``):
flags + config file → config → run, one clear message on bad input."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError
from .config import AugmentConfig, TransferConfig
from .config_io import add_config_flags, config_from_args

# The embedded defaults: what a job runs with no --config (package data, so an installed copy has them).
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
DEFAULT_CONFIGS = {AugmentConfig: CONFIG_DIR / "embedded_augment.yaml",
                   TransferConfig: CONFIG_DIR / "embedded_transfer.yaml"}

USAGE = {
    AugmentConfig: """\
Generate a stylized augmentation dataset: every prompt × every style reference × k variants → Parquet shards.

    python jobs/augment.py                                  # the embedded default on a local Ray (~1 min, 2 CPUs)
    python jobs/augment.py --prompts 4 --styles 3 --variants 2 --steps 10 --out /tmp/aug
    ray job submit --working-dir . -- python jobs/augment.py --config my.yaml

Without ``--config`` the embedded default (hyperlora_core/pipeline/configs/embedded_augment.yaml) is the config; flags
override the file. A rerun with the same config finishes what is missing and skips written shards.
""",
    TransferConfig: """\
Restyle an existing clip library by DDIM inversion: every source clip × every target style → Parquet shards.

    python jobs/transfer.py                                 # the embedded default on a local Ray
    python jobs/transfer.py --source /data/HumanML3D --styles 5 --sources 100 --out s3://bucket/restyled
    ray job submit --working-dir . -- python jobs/transfer.py --config my.yaml

Sources: a HumanML3D directory, a folder of .npy clips, or Parquet shards (this pipeline's own output
included). The target text is ``--text`` or each clip's own caption where known. Same output schema
as augment, with the source clip id.
""",
}


def main_for(cls, argv: list[str] | None = None) -> int:
    """Run the job of config class ``cls`` (AugmentConfig or TransferConfig) from command-line flags; exit code."""
    default_config, doc = DEFAULT_CONFIGS[cls], USAGE[cls]
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_flags(parser, cls)
    if "-h" in argv or "--help" in argv:
        parser.parse_args(argv)
        return 0
    if not any(a == "--config" or a.startswith("--config=") for a in argv):
        print(f"config: {default_config} (the embedded default; --config FILE to use your own)", flush=True)
        argv = ["--config", str(default_config)] + argv
    try:
        cfg = config_from_args(cls, argv)
        from .ray_runner import run  # Ray is imported only once a job really runs (--help stays fast)

        manifest = run(cfg, log=lambda line: print(line, flush=True))
    except InputError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        return 2
    out = (manifest.get("config") or {}).get("out", cfg.out)
    if not manifest.get("nothing_to_do"):
        print(f"output: {out}\n  look at it:  hyperlora inspect {out}\n  check it:    hyperlora validate {out}\n"
              f"  in Python:   from hyperlora_core.shards import read_output; read_output({out!r})",
              flush=True)
    return 0
