"""Restyle an existing clip library by DDIM inversion (``--help`` lists the flags and examples).

    python jobs/transfer.py         # the embedded default on a local Ray
    ray job submit --working-dir . -- python jobs/transfer.py --config my.yaml
"""
from __future__ import annotations

from hyperlora_core.pipeline.config import TransferConfig
from hyperlora_core.pipeline.entry import main_for


def main(argv: list[str] | None = None) -> int:
    return main_for(TransferConfig, argv=argv)


if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
