"""The style ladder (docs/fidelity.md): at which stage of the model does a style disappear?

    python jobs/diagnose.py                                   # shipped bundle, embedded corpus
    python jobs/diagnose.py --weights out/train/embedded/bundle --clips 4 --steps 10
    python jobs/diagnose.py --gait                            # the gait probe only (foot skating, speed)
    python jobs/diagnose.py --blends 8                        # the ladder on 8 held-out blends of seen styles
    python jobs/diagnose.py --encoder-probe                   # does f_θ's embedding carry the unseen styles?
    python jobs/diagnose.py --film-oracle WideLegs --weights out/train/embedded-val/bundle   # can FiLM carry it?
    python jobs/diagnose.py --styles Crouched,LeanLeft --reference-fit-steps 300 --reference-fit-prompt caption --w-style 1
    python jobs/diagnose.py --styles Zombie --variant s2:style_cfg=stylized,w_text=2   # one more guided rung

For each style with a physical defining statistic (pelvis height, wrists above the head, arms forward,
trunk lean, forward bend, stance width, knee height, arm span, cadence), measures the effect against
Neutral on real clips, VAE reconstructions, teacher-forced x̂0 with and without the adapter, and full
samples without CFG, with CFG and with style guidance, beside the style classifier's recognition.
Writes OUT/ladder.json and OUT/ladder.md. ``--gait`` runs the gait probe instead: unstylized samples of 8
locomotion prompts at w_text 3 and 1 beside the corpus's Neutral walks, measured for foot skating, root
speed, stance-foot speed, toe lift, plant ratio and the latents' power in the gait band; and the Neutral walks
renoised to several sampler steps and denoised back, which says at which noise level the gait is lost
(OUT/gait.json, OUT/gait.md). ``--encoder-probe`` reads the style encoder alone: a linear read-out from its
embedding to the style statistics, fitted on the styles the bundle trained on, predicts the held-out ones
(eval/encoder_probe.py); then f_ψ against a linear map from the embedding to its FiLM update, fitted on the same
styles, on the teacher-forced x̂0 (eval/film_probe.py). OUT/encoder_probe.json, OUT/encoder_probe.md.
``--film-oracle STYLE`` fits the best embedding through f_ψ and free FiLM factors on the style's own clips and
measures them on its walks (eval/film_oracle.py; a validation style only: it fits on the style). OUT/film_oracle_STYLE.md.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

import torch

from hyperlora_core.diffusion import SamplerConfig
from hyperlora_core.fileio import write_text
from hyperlora_core.judges.classifier import load_classifier
from hyperlora_core.judges.classifier import CLASSIFIER_NAME
from hyperlora_core.judges.scorer import resolve_scorers
from hyperlora_core.eval.gait import GaitConfig, gait_markdown, run_gait_probe
from hyperlora_core.eval.encoder_probe import encoder_probe, encoder_probe_markdown
from hyperlora_core.eval.film_probe import film_probe_markdown, linear_film_probe
from hyperlora_core.eval.film_oracle import OracleConfig, film_oracle, film_oracle_markdown
from hyperlora_core.data import Style100
from hyperlora_core.diffusion.generate import encode_style_refs
from hyperlora_core.data.corpus.mixtures import MAX_PER_STYLE, plan_blends, write_style_mixtures
from hyperlora_core.data.corpus.style_contents import seen_styles
from hyperlora_core.errors import InputError
from hyperlora_core.eval.ladder import (HELD_OUT_GROUP, WALK_CONTENTS, LadderConfig, blend_style_clips,
                                        corpus_style_clips, ladder_markdown, mark_held_out, parse_variant,
                                        run_ladder)
from hyperlora_core.motion.style_stats import STYLE_STATISTIC
from hyperlora_core.training.recipe import RECIPES
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.training.data import CONTENT_CAPTIONS
from hyperlora_core.pipeline.sources import ensure_corpus
from hyperlora_core.weights import EMBEDDED_DIR


def held_out_blends(folder: Path, n: int, clips: int) -> list:
    """Ladder rows of ``n`` blends of two seen styles that both have a defining statistic, none of them a pair the
    blends recipe ``embedded-mix`` trains on: how far a style never trained on, between seen ones, comes through.
    (``embedded-mix-val`` draws its blends from fewer styles and may share a pair with these.)"""
    training = RECIPES["embedded-mix"].blends()
    blends = plan_blends(n, seed=1, styles=[s for s in STYLE_STATISTIC if s in seen_styles()], exclude=training)
    # content codes cycle through 8, 3 of them walks: 3 clips a code give `clips` walks and a reference beside them
    write_style_mixtures(folder, n, per_style=min(MAX_PER_STYLE, 8 * (clips // 3 + 1)), seed=1, blends=blends)
    return blend_style_clips(folder, blends)


def bundle_held_out(weights: Path, style_dir: Path) -> list[str]:
    """The styles a bundle never trained on: the corpus's unseen ones and those its recipe (training_report.json's
    ``recipe``, when it is a known one) held out besides."""
    held = list(Style100(style_dir).unseen_styles())
    report = weights / "training_report.json"
    recipe = json.loads(report.read_text()).get("recipe") if report.exists() else None
    if isinstance(recipe, str) and recipe in RECIPES:
        held += [s for s in RECIPES[recipe].hold_out if s not in held]
    return held


def _encoder_probe(args, bundle, started: float) -> int:
    style_dir = ensure_corpus(args.corpus, "100style")
    held = args.held_out.split(",") if args.held_out else bundle_held_out(args.weights, style_dir)
    with torch.no_grad():
        report = encoder_probe(lambda clips: encode_style_refs(bundle, list(clips)).numpy(), style_dir, held)
    styles, neutral = corpus_style_clips(style_dir, None)
    references: dict[str, list] = {}
    for clip in Style100(style_dir):
        if clip.content in WALK_CONTENTS:
            references.setdefault(clip.style, []).append(clip.features)
    report["linear_film"] = linear_film_probe(bundle, styles, neutral, references, held, t=args.probe_t,
                                              clips=args.clips, log=lambda m: print(m, flush=True))
    report.update(weights=str(args.weights), model_hash=bundle.content_hash(),
                  seconds=round(time.perf_counter() - started, 1))
    md = ("## The encoder: is the held-out style in f_θ's embedding?\n\n" + encoder_probe_markdown(report)
          + "\n## The hypernetwork: would a linear f_ψ carry it?\n\n" + film_probe_markdown(report["linear_film"]))
    write_text(args.out / "encoder_probe.json", json.dumps(report, indent=1))
    write_text(args.out / "encoder_probe.md", md)
    print(md)
    print(f"wrote {args.out / 'encoder_probe.md'} in {report['seconds']} s")
    return 0


def _film_oracle(args, bundle, started: float) -> int:
    style = args.film_oracle
    if style not in STYLE_STATISTIC:
        print(f"error: --film-oracle: {style!r} has no defining statistic; expected one of {sorted(STYLE_STATISTIC)}")
        return 2
    walks: dict[str, list] = {}
    others = []
    for clip in Style100(ensure_corpus(args.corpus, "100style")):
        if clip.style not in (style, "Neutral"):
            continue
        item = (clip.features, clip.content)
        if clip.content in WALK_CONTENTS:
            walks.setdefault(clip.style, []).append(item)
        elif clip.style == style:
            others.append(item)
    # the measured walks are the ladder's; the fit sees the style's other clips (runs, turns, idles, ...)
    measured, fit = walks.get(style, [])[: args.clips], walks.get(style, [])[args.clips:] + others
    fit = fit[: args.fit_clips] if args.fit_clips else fit
    # the sampled rows' reference fit: --reference-fit-steps where given, else the oracle's own default
    cfg = OracleConfig(steps=args.oracle_steps, t=args.probe_t,
                       reference_fit_steps=args.reference_fit_steps or OracleConfig.reference_fit_steps)
    sampler = None
    if args.oracle_sampled:
        sampler = SamplerConfig(steps=args.steps, w_text=args.w_text, w_style=args.w_style,
                                guidance_lambda=args.guidance_lambda, foot_lambda=args.foot_lambda,
                                guidance_space=args.guidance_space, reference_fit_prompt=args.reference_fit_prompt)
    report = film_oracle(bundle, style, fit, measured, walks.get("Neutral", [])[: args.clips], cfg,
                         log=lambda m: print(m, flush=True), sampler=sampler)
    report.update(weights=str(args.weights), model_hash=bundle.content_hash(),
                  seconds=round(time.perf_counter() - started, 1))
    name = f"film_oracle_{style}" + (f"_fit{args.fit_clips}" if args.fit_clips else "")
    write_text(args.out / f"{name}.json", json.dumps(report, indent=1))
    write_text(args.out / f"{name}.md", film_oracle_markdown(report))
    print(film_oracle_markdown(report))
    print(f"wrote {args.out / (name + '.md')} in {report['seconds']} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--weights", type=Path, default=EMBEDDED_DIR, help="model bundle directory")
    p.add_argument("--corpus", type=Path, default=REPO / "out" / "corpus")
    p.add_argument("--scorers", default="embedded", help="'embedded', 'none' or a scorer directory")
    p.add_argument("--out", type=Path, default=REPO / "out" / "diagnose")
    p.add_argument("--styles", default=None, help="comma-separated styles (default: every style with a statistic)")
    p.add_argument("--clips", type=int, default=LadderConfig.clips_per_style, help="clips per style")
    p.add_argument("--steps", type=int, default=LadderConfig.steps, help="DDIM steps of the sampled rungs")
    d = SamplerConfig()
    p.add_argument("--w-text", type=float, default=d.w_text, help="text CFG weight of rungs 5 and 6")
    p.add_argument("--w-style", type=float, default=d.w_style, help="style CFG weight of rungs 5 and 6")
    p.add_argument("--guidance-lambda", type=float, default=d.guidance_lambda, help="style-guidance step of rung 6")
    p.add_argument("--guidance-space", default=d.guidance_space, choices=("latent", "motion"),
                   help="where rung 6's style-guidance loss reads ẑ0: latent (the paper's) or motion (through the VAE)")
    p.add_argument("--foot-lambda", type=float, default=d.foot_lambda,
                   help="foot-contact guidance step on every sampled clip (default 0: off; docs/fidelity.md)")
    p.add_argument("--reference-fit-steps", type=int, default=d.reference_fit_steps,
                   help="the sampled rungs fit each reference's FiLM factors to it first (0: f_ψ's; "
                        "diffusion/reference_fit.py)")
    p.add_argument("--reference-fit-prompt", default=d.reference_fit_prompt, choices=("caption", "empty"))
    p.add_argument("--reference-fit-gate", action=argparse.BooleanOptionalAction, default=d.reference_fit_gate,
                   help="fit only references outside the bundle's trained styles; those inside keep f_ψ's factors")
    p.add_argument("--style-cfg", default=d.style_cfg, choices=("paper", "stylized"),
                   help="the sampled rungs' style-row guidance (SamplerConfig.style_cfg)")
    p.add_argument("--w-text-stylized", type=float, default=d.w_text_stylized,
                   help="the style rows' text weight under --style-cfg stylized (unset: --w-text)")
    p.add_argument("--variant", action="append", default=[], metavar="NAME:FIELD=VALUE[,FIELD=VALUE]",
                   help="a further sampled rung of the ladder under the flags above with these SamplerConfig fields "
                        "changed (style guidance on unless set), e.g. s2:style_cfg=stylized,w_text=2; repeatable. "
                        "Reference fits are shared with the rungs that fit the same way")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--gait", action="store_true", help="run the gait probe instead of the ladder")
    p.add_argument("--blends", type=int, default=0,
                   help="run the ladder on N held-out blends of seen styles instead (pairs embedded-mix does not train on)")
    p.add_argument("--encoder-probe", action="store_true", help="run the encoder probe instead of the ladder")
    p.add_argument("--film-oracle", default=None, metavar="STYLE",
                   help="run the FiLM oracle on one style with a defining statistic instead of the ladder")
    p.add_argument("--oracle-steps", type=int, default=OracleConfig.steps)
    p.add_argument("--oracle-sampled", action="store_true",
                   help="the FiLM oracle also samples the walks' captions (the sampler flags above, --steps)")
    p.add_argument("--fit-clips", type=int, default=0,
                   help="the FiLM oracle fits on this many of the style's other clips (0: all; 1: one reference)")
    p.add_argument("--probe-t", type=int, default=800, help="the noise level of the encoder probe's linear-f_ψ rung")
    p.add_argument("--held-out", default=None,
                   help="comma-separated styles the encoder probe predicts (default: the bundle's recipe's held-out "
                        "styles and the corpus's unseen ones)")
    args = p.parse_args(argv)
    sampler = SamplerConfig(w_text=args.w_text, w_style=args.w_style, guidance_lambda=args.guidance_lambda,
                            foot_lambda=args.foot_lambda, guidance_space=args.guidance_space,
                            reference_fit_steps=args.reference_fit_steps,
                            reference_fit_prompt=args.reference_fit_prompt, style_cfg=args.style_cfg,
                            w_text_stylized=args.w_text_stylized, reference_fit_gate=args.reference_fit_gate)
    try:  # before anything loads: a typo in a variant must not cost a bundle load
        variants = tuple(parse_variant(v, sampler) for v in args.variant)
        cfg = LadderConfig(clips_per_style=args.clips, steps=args.steps, sampler=sampler, variants=variants)
    except (InputError, ValueError) as exc:
        print(f"diagnose: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    bundle = ModelBundle.load(args.weights)
    if args.encoder_probe:
        return _encoder_probe(args, bundle, started)
    if args.film_oracle:
        return _film_oracle(args, bundle, started)
    if args.gait:
        _, neutral = corpus_style_clips(ensure_corpus(args.corpus, "100style"), ["Neutral"])
        captions = [CONTENT_CAPTIONS[c][0] for c in neutral.contents]
        gait = GaitConfig(steps=args.steps, sampler=SamplerConfig(foot_lambda=args.foot_lambda))
        report = run_gait_probe(bundle, gait, neutral.clips, captions, log=lambda m: print(m, flush=True))
        report.update(weights=str(args.weights), model_hash=bundle.content_hash(),
                      seconds=round(time.perf_counter() - started, 1))
        write_text(args.out / "gait.json", json.dumps(report, indent=1))
        write_text(args.out / "gait.md", gait_markdown(report))
        print(gait_markdown(report))
        return 0
    scorers = resolve_scorers(args.scorers)
    classifier = load_classifier(scorers, CLASSIFIER_NAME) if scorers is not None else None
    corpus_styles = ensure_corpus(args.corpus, "100style")
    styles, neutral = corpus_style_clips(corpus_styles, args.styles.split(",") if args.styles else None)
    held = mark_held_out(styles, bundle_held_out(args.weights, corpus_styles))
    if held:
        print(f"the bundle's recipe held out {', '.join(held)}: reported as {HELD_OUT_GROUP!r}, not seen", flush=True)
    name = "ladder"
    if args.blends:
        styles, name = held_out_blends(args.out / "held_out_blends", args.blends, args.clips), "ladder_blends"
    report = run_ladder(bundle, styles, neutral, cfg, classifier, log=lambda m: print(m, flush=True))
    report["weights"] = str(args.weights)
    report["model_hash"] = bundle.content_hash()
    report["seconds"] = round(time.perf_counter() - started, 1)
    write_text(args.out / f"{name}.json", json.dumps(report, indent=1))
    write_text(args.out / f"{name}.md", ladder_markdown(report))
    print(ladder_markdown(report))
    print(f"wrote {args.out / (name + '.md')} in {report['seconds']} s")
    return 0


if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
