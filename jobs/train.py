"""Train the backbone and the HyperLoRA adapter from a recipe, and write a model bundle.

    python jobs/train.py --recipe embedded            # reproduces the shipped embedded weights
    python jobs/train.py --recipe embedded --scale 0.05 --out /tmp/quick   # a quick smoke run
    python jobs/train.py --recipe embedded-nosupcon --backbone-runs out/train/embedded   # adapter ablation
    python jobs/train.py --recipe embedded --vae-from hyperlora_core/weights/embedded      # keep a bundle's VAE
    python jobs/train.py --recipe embedded-contents --backbone-from hyperlora_core/weights/embedded  # adapter only
    python jobs/train.py --strip-only                 # re-render the shipped bundle's style strip at its defaults
    python jobs/train.py --prototypes-only --recipe embedded-val --out out/train/embedded-val/bundle   # gate data

Runs in this process (the stages are sequential and small); each stage resumes from its last checkpoint
under ``--runs``. The corpus is written first when ``--corpus`` has none.
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.training.recipe import RECIPES
from hyperlora_core.training.run import train_and_report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recipe", default="embedded", choices=sorted(RECIPES))
    p.add_argument("--corpus", type=Path, default=REPO / "out" / "corpus", help="embedded corpus directory")
    p.add_argument("--runs", type=Path, default=None, help="checkpoints (default: out/train/<recipe>)")
    p.add_argument("--out", type=Path, default=None, help="bundle directory (default: out/train/<recipe>/bundle)")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every stage's step count")
    p.add_argument("--backbone-runs", type=Path, default=None,
                   help="reuse the finished VAE and denoiser checkpoints of another run (ablations of the adapter)")
    p.add_argument("--vae-from", type=Path, default=None,
                   help="a bundle directory whose trained VAE replaces the VAE stage (same VAE config and corpus)")
    p.add_argument("--backbone-from", type=Path, default=None,
                   help="a bundle directory whose VAE and denoiser replace those stages: only the adapter trains")
    p.add_argument("--strip-only", action="store_true",
                   help="train nothing: re-render the style strip of the bundle at --out (default: the shipped one) "
                        "at the embedded sampler defaults and rewrite its training_report.json entry")
    p.add_argument("--prototypes-only", action="store_true",
                   help="train nothing: compute the style prototypes of the bundle at --out (default: the shipped one) "
                        "from --recipe's training styles in --corpus and save the bundle with them (its hash changes)")
    args = p.parse_args(argv)
    if args.prototypes_only:
        from hyperlora_core.training.run import add_prototypes
        from hyperlora_core.weights import EMBEDDED_DIR

        bundle_dir = args.out or EMBEDDED_DIR
        if not (bundle_dir / "config.json").is_file():
            p.error(f"--prototypes-only: {bundle_dir} holds no bundle (no config.json)")
        if not (args.corpus / "100style").is_dir():
            p.error(f"--prototypes-only: {args.corpus / '100style'} does not exist (write the corpus first: "
                    "hyperlora corpus)")
        print(json.dumps(add_prototypes(bundle_dir, args.corpus, RECIPES[args.recipe],
                                        log=lambda line: print(line, flush=True)), indent=1))
        return 0
    if args.strip_only:
        from hyperlora_core.training.run import restrip
        from hyperlora_core.weights import EMBEDDED_DIR

        bundle_dir = args.out or EMBEDDED_DIR
        if not (bundle_dir / "config.json").is_file():
            p.error(f"--strip-only: {bundle_dir} holds no bundle (no config.json)")
        if not (args.corpus / "100style").is_dir():
            p.error(f"--strip-only: {args.corpus / '100style'} does not exist (write the corpus first: hyperlora corpus)")
        print(json.dumps(restrip(bundle_dir, args.corpus, log=lambda line: print(line, flush=True)), indent=1))
        return 0
    if args.vae_from is not None and args.backbone_from is not None:
        p.error("--vae-from and --backbone-from: give one (--backbone-from takes the VAE too)")

    recipe = RECIPES[args.recipe]
    if args.scale != 1.0:
        recipe = recipe.scaled(args.scale)
    runs = args.runs or REPO / "out" / "train" / recipe.name
    if args.backbone_runs is not None:
        for stage in ("vae", "denoiser"):
            src, dst = args.backbone_runs / stage, runs / stage
            if not (src / "last").is_dir():
                p.error(f"--backbone-runs: {src / 'last'} does not exist (train that backbone first)")
            if not dst.exists():
                shutil.copytree(src, dst)
    vae_from = ModelBundle.load(args.vae_from) if args.vae_from is not None else None
    backbone_from = ModelBundle.load(args.backbone_from) if args.backbone_from is not None else None
    report = train_and_report(recipe, args.corpus, runs, args.out or runs / "bundle",
                              log=lambda line: print(line, flush=True), vae_from=vae_from, backbone_from=backbone_from,
                              scale=args.scale)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
