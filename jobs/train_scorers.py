"""Train the per-clip judges that ship in ``hyperlora_core/weights/scorers`` (style classifier and
text-motion evaluator, :mod:`hyperlora_core.eval.scorer_recipe`).

    python jobs/train_scorers.py                                   # reproduces the shipped scorers
    python jobs/train_scorers.py --scale 0.05 --out /tmp/scorers   # a quick smoke run

Each model resumes from its last checkpoint under ``--runs``; the corpus is written first when
``--corpus`` has none.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

from hyperlora_core.judges.scorer import SHIPPED_SCORERS
from hyperlora_core.eval.scorer_recipe import SCORERS, train_scorers


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", type=Path, default=REPO / "out" / "corpus", help="embedded corpus directory")
    p.add_argument("--runs", type=Path, default=REPO / "out" / "train" / "scorers", help="checkpoints")
    p.add_argument("--out", type=Path, default=SHIPPED_SCORERS, help="where the scorer files go")
    p.add_argument("--scale", type=float, default=1.0, help="multiply both step counts")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    if not (args.corpus / "humanml3d").is_dir():
        from hyperlora_core.data.corpus import write_corpus

        print(f"writing the embedded corpus to {args.corpus}", flush=True)
        write_corpus(args.corpus)
    recipe = SCORERS if args.scale == 1.0 else SCORERS.scaled(args.scale)
    report = train_scorers(recipe, args.corpus, args.runs, args.out, log=lambda line: print(line, flush=True))
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
