"""Train the backbone and the HyperLoRA adapter from a recipe, and write a model bundle.

    python jobs/train.py --recipe embedded            # reproduces the shipped embedded weights
    python jobs/train.py --recipe embedded --scale 0.05 --out /tmp/quick   # a quick smoke run

Runs in this process (the stages are sequential and small); each stage resumes from its last checkpoint
under ``--runs``. The corpus is written first when ``--corpus`` has none.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hyperlora_core.data.corpus import write_corpus  # noqa: E402
from hyperlora_core.training.recipe import RECIPES, run_recipe  # noqa: E402
from hyperlora_core.training.report import style_strip, vae_reconstruction_error  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recipe", default="embedded", choices=sorted(RECIPES))
    p.add_argument("--corpus", type=Path, default=REPO / "out" / "corpus", help="embedded corpus directory")
    p.add_argument("--runs", type=Path, default=None, help="checkpoints (default: out/train/<recipe>)")
    p.add_argument("--out", type=Path, default=None, help="bundle directory (default: out/train/<recipe>/bundle)")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every stage's step count")
    args = p.parse_args(argv)

    recipe = RECIPES[args.recipe]
    if args.scale != 1.0:
        recipe = recipe.scaled(args.scale)
    runs = args.runs or REPO / "out" / "train" / recipe.name
    out = args.out or runs / "bundle"
    started = time.perf_counter()
    if not (args.corpus / "humanml3d").is_dir():
        print(f"writing the embedded corpus to {args.corpus}")
        write_corpus(args.corpus)
    bundle, history = run_recipe(recipe, args.corpus, runs)
    content_hash = bundle.save(out)
    report = {
        "recipe": recipe.name,
        "scale": args.scale,
        "bundle": str(out),
        "content_hash": content_hash,
        "seconds": round(time.perf_counter() - started, 1),
        "stage_seconds": {k: round(v, 1) for k, v in history["seconds"].items()},
        "final_losses": {k: history[k][-1] if history[k] else None for k in ("vae", "denoiser", "adapter")},
        "vae_reconstruction": vae_reconstruction_error(bundle, args.corpus / "humanml3d"),
        "style_strip": style_strip(bundle, args.corpus / "100style", out / "style_strip.png"),
    }
    (out / "training_report.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
