"""Restyle an existing clip library by DDIM inversion: every source clip × every target style → Parquet shards.

    python jobs/transfer.py                                 # the embedded default on a local Ray
    python jobs/transfer.py --source /data/HumanML3D --styles 5 --sources 100 --out s3://bucket/restyled
    ray job submit --working-dir . -- python jobs/transfer.py --config my.yaml

Sources: a HumanML3D directory, a folder of .npy clips, or Parquet shards (this pipeline's own output
included). The target text is ``--text`` or each clip's own caption where known. Same output schema
as augment, with the source clip id.
"""
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from jobs.entry import main_for  # noqa: E402

from hyperlora_core.pipeline.config import TransferConfig  # noqa: E402

DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "embedded_transfer.yaml"


def main(argv: list[str] | None = None) -> int:
    return main_for(TransferConfig, DEFAULT_CONFIG, __doc__, argv)


if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
