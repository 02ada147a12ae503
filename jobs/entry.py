"""Command-line entry shared by the pipeline jobs: flags + config file → config → run, one clear message on bad input."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.config_io import add_config_flags, config_from_args


def main_for(cls, default_config: Path, doc: str | None, argv: list[str] | None = None) -> int:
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
        from jobs.pipeline import run

        manifest = run(cfg, log=lambda line: print(line, flush=True))
    except InputError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        return 2
    out = (manifest.get("config") or {}).get("out", cfg.out)
    if not manifest.get("nothing_to_do"):
        print(f"output: {out}\n  look at it:  hyperlora inspect {out}\n  check it:    hyperlora validate {out}\n"
              f"  in Python:   from hyperlora_core.shards.read import read_output; read_output({out!r})",
              flush=True)
    return 0
