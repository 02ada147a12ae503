"""Generate a stylized augmentation dataset: every prompt × every style reference × k variants → Parquet shards.

    python jobs/augment.py                                  # the embedded default on a local Ray (~1 min, 2 CPUs)
    python jobs/augment.py --prompts 4 --styles 3 --variants 2 --steps 10 --out /tmp/aug
    ray job submit --working-dir . -- python jobs/augment.py --config my.yaml

Without ``--config`` the embedded default (jobs/configs/embedded_augment.yaml) is the config; flags
override the file. A rerun with the same config finishes what is missing and skips written shards.
"""
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from jobs.entry import main_for  # noqa: E402

from hyperlora_core.pipeline.config import AugmentConfig  # noqa: E402

DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "embedded_augment.yaml"


def main(argv: list[str] | None = None) -> int:
    return main_for(AugmentConfig, DEFAULT_CONFIG, __doc__, argv)


if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
