"""The paper's evaluation protocol as a command (``jobs/eval.py``, ``hyperlora eval``): flags → every row an
augment job of the Ray pipeline → scores → report (docs/design.md §8)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..diffusion import SamplerConfig
from ..errors import InputError
from ..fileio import read_json
from ..motion import features_to_joints
from ..motion.metrics import foot_skating_ratio
from ..progress import Progress
from ..pipeline.sources import ensure_corpus, load_prompts
from ..shards.read import read_output
from .assets import AssetSettings, judge_identity, load_assets, seed_shipped_judges
from .ceiling import fid_ceiling, judge_ceiling
from .style_aware import NAME as STYLE_AWARE_NAME, style_aware_scorer
from .protocol import (CEILING, GROUND_TRUTH, TABLE_ROWS, VALIDATION_ROWS, EvalSettings, row_config, row_weights,
                       score_clips, sweep_rows)
from .report import write_report

USAGE = """\
The paper's evaluation protocol on the embedded corpus: every row an augment job of the Ray pipeline, then scored.

    python jobs/eval.py                                   # all rows + the λ sweep (see the README for its time)
    python jobs/eval.py --prompts 16 --steps 10 --rows 1,2,6 --sweep ""       # a quick look
    python jobs/eval.py --weights-nosupcon out/train/embedded-nosupcon/bundle  # with the SupCon ablation rows

Writes OUT/report.md (tables, the paper's directions checked), OUT/report.json, OUT/sra_vs_fid.png;
each row's shards stay under OUT/rows/<row> (a rerun reuses them, and the trained metric models
under OUT/models).
"""


def _parser() -> argparse.ArgumentParser:
    d = EvalSettings()
    p = argparse.ArgumentParser(description=USAGE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=d.out, help=f"report and row outputs (default {d.out})")
    p.add_argument("--corpus", default=d.corpus, help=f"embedded corpus, written if missing (default {d.corpus})")
    p.add_argument("--weights", default=d.weights, help="model bundle of the full method (default: shipped)")
    p.add_argument("--weights-nosupcon", default=None, help="bundle trained with --recipe embedded-nosupcon "
                   "(rows 3, 4, 5c, 5d; skipped, saying so, without it)")
    p.add_argument("--weights-validation", default=None, help="bundle trained with --recipe embedded-val (or a "
                   "variant): adds row 5v, the validation styles it held out")
    p.add_argument("--prompts", type=int, default=d.prompts, help=f"test prompts per row (default {d.prompts})")
    p.add_argument("--steps", type=int, default=d.steps, help=f"DDIM steps (default {d.steps})")
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--w-text", type=float, default=d.sampler.w_text, help="text CFG weight (default: the embedded bundle's)")
    p.add_argument("--w-style", type=float, default=d.sampler.w_style, help="style CFG weight (default: the embedded bundle's)")
    p.add_argument("--foot-lambda", type=float, default=d.sampler.foot_lambda,
                   help="foot-contact guidance step on every row (default: the embedded bundle's; 0 turns it off; docs/fidelity.md)")
    p.add_argument("--guidance-lambda", type=float, default=d.sampler.guidance_lambda,
                   help="style-guidance step λ of the guided rows (default: the embedded bundle's)")
    p.add_argument("--guidance-space", default=d.sampler.guidance_space, choices=("latent", "motion"),
                   help="where the style-guidance loss reads ẑ0: latent (the paper's) or motion (through the VAE)")
    p.add_argument("--guidance-window", default=f"{d.sampler.guidance_start},{d.sampler.guidance_end}",
                   help="START,END: the fractions of the reverse process where style guidance runs "
                        "(step k of K iff START <= k/K < END; default: every step; foot guidance runs at every step)")
    p.add_argument("--text-guidance-start", type=float, default=d.sampler.text_guidance_start,
                   help="fraction of the reverse process before which text CFG is off (default: the bundle's)")
    p.add_argument("--reference-fit-steps", type=int, default=d.sampler.reference_fit_steps,
                   help="fit each reference's FiLM factors to it by this many Adam steps before sampling (0, the "
                        "default and the paper's: f_ψ's factors; diffusion/reference_fit.py)")
    p.add_argument("--reference-fit-lr", type=float, default=d.sampler.reference_fit_lr)
    p.add_argument("--reference-fit-batch", type=int, default=d.sampler.reference_fit_batch)
    p.add_argument("--reference-fit-prior", type=float, default=d.sampler.reference_fit_prior,
                   help="the fit's pull towards f_ψ's factors, μ (SamplerConfig.reference_fit_prior; 0: none)")
    p.add_argument("--reference-fit-until", type=float, default=d.sampler.reference_fit_until,
                   help="the fraction of the reverse steps, from the noisiest, that read the fitted FiLM tables; "
                        "f_ψ's after (SamplerConfig.reference_fit_until; 1: every step)")
    p.add_argument("--reference-fit-noisiest", type=float, default=d.sampler.reference_fit_noisiest,
                   help="the fraction of the sampler's timesteps, from the noisiest, the fit draws from "
                        "(SamplerConfig.reference_fit_noisiest; 1: all)")
    p.add_argument("--reference-fit-gate", action=argparse.BooleanOptionalAction, default=d.sampler.reference_fit_gate,
                   help="fit only references outside the styles f_ψ trained on (the bundle's style prototypes); "
                        "those inside keep f_ψ's factors (SamplerConfig.reference_fit_gate)")
    p.add_argument("--reference-fit-prompt", default=d.sampler.reference_fit_prompt, choices=("caption", "empty"),
                   help="the text the fit conditions on: the reference's caption (100STYLE: its content's) or the "
                        "empty prompt")
    p.add_argument("--style-cfg", default=d.sampler.style_cfg, choices=("paper", "stylized"),
                   help="a style row's guidance: the paper's 3-way rule, or text CFG inside the stylized model "
                        "(SamplerConfig.style_cfg; w_style is then not read)")
    p.add_argument("--w-text-stylized", type=float, default=d.sampler.w_text_stylized,
                   help="the style rows' text weight under --style-cfg stylized (default: the embedded bundle's; "
                        "unset: --w-text); rows without a style keep --w-text")
    p.add_argument("--rows", default="all", help="comma-separated row keys (1,2,3,4,5a..5d,6,7; ceiling: the judges on real stylized clips) or 'all'")
    p.add_argument("--sweep", default="0,0.5,1,1.5,2", help="style-guidance step sizes λ to sweep ('' for none)")
    p.add_argument("--classifier-steps", type=int, default=AssetSettings.classifier_steps)
    p.add_argument("--evaluator-steps", type=int, default=AssetSettings.evaluator_steps)
    p.add_argument("--style-aware-evaluator", action="store_true",
                   help="also score R-Precision with an evaluator trained on the seen styles' gesture clips too "
                        "(trained under OUT/models/evaluator_style_aware the first time; docs/fidelity.md)")
    p.add_argument("--small-models", action="store_true", help="tiny classifier/evaluator (tests)")
    p.add_argument("--judges", default="train", choices=("train", "shipped"),
                   help="where OUT/models' judges come from when it has none: trained here at --classifier-steps / "
                        "--evaluator-steps (hours on 2 CPUs), or the shipped scorers (hyperlora_core/weights/scorers, "
                        "which the README's tables were read with). Under train, a judge kept there from another "
                        "number of steps is refused; the report names the judges that scored it")
    p.add_argument("--ray-address", default=None)
    return p


def guidance_window(text: str) -> tuple[float, float]:
    """``"START,END"`` as the sampler's guidance window; ValueError naming what was found otherwise."""
    try:
        start, end = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"expected START,END (two numbers), found {text!r}") from None
    if not 0.0 <= start <= end <= 1.0:
        raise ValueError(f"expected 0 <= START <= END <= 1, found {text!r}")
    return start, end


def _settings(args, out: Path, corpus: Path, window: tuple[float, float]) -> EvalSettings:
    return EvalSettings(out=str(out), corpus=str(corpus), weights=args.weights,
                        weights_nosupcon=args.weights_nosupcon and str(Path(args.weights_nosupcon).resolve()),
                        weights_validation=args.weights_validation and str(Path(args.weights_validation).resolve()),
                        prompts=args.prompts, steps=args.steps, batch_size=args.batch_size,
                        sampler=SamplerConfig(w_text=args.w_text, w_style=args.w_style, foot_lambda=args.foot_lambda,
                                              guidance_space=args.guidance_space,
                                              guidance_lambda=args.guidance_lambda,
                                              guidance_start=window[0], guidance_end=window[1],
                                              text_guidance_start=args.text_guidance_start,
                                              reference_fit_steps=args.reference_fit_steps,
                                              reference_fit_lr=args.reference_fit_lr,
                                              reference_fit_batch=args.reference_fit_batch,
                                              reference_fit_prompt=args.reference_fit_prompt,
                                              reference_fit_prior=args.reference_fit_prior,
                                              reference_fit_until=args.reference_fit_until,
                                              reference_fit_noisiest=args.reference_fit_noisiest,
                                              reference_fit_gate=args.reference_fit_gate,
                                              style_cfg=args.style_cfg, w_text_stylized=args.w_text_stylized),
                        ray_address=args.ray_address)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    log = lambda line: print(line, flush=True)  # noqa: E731
    try:
        sweep = [float(x) for x in args.sweep.split(",") if x.strip()]
    except ValueError:
        print(f"error: --sweep: expected comma-separated numbers, found {args.sweep!r}", file=sys.stderr)
        return 2
    try:
        window = guidance_window(args.guidance_window)
    except ValueError as err:
        print(f"error: --guidance-window: {err}", file=sys.stderr)
        return 2
    wanted = None if args.rows == "all" else {k.strip() for k in args.rows.split(",") if k.strip()}
    known = {r.key for r in TABLE_ROWS + VALIDATION_ROWS} | {GROUND_TRUTH, CEILING}
    if wanted is not None and wanted - known:
        print(f"error: --rows: unknown {sorted(wanted - known)}; expected some of {sorted(known)}", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    corpus = Path(args.corpus).resolve()
    try:
        settings = _settings(args, out, corpus, window)
    except ValueError as err:  # SamplerConfig names the field it refuses
        print(f"error: {err}", file=sys.stderr)
        return 2
    from ..pipeline.ray_runner import run  # Ray is imported only once rows really run

    started = time.perf_counter()
    try:
        ensure_corpus(corpus, "humanml3d", log)
        if args.judges == "shipped":
            seed_shipped_judges(out / "models", log)
        judge_settings = AssetSettings(args.classifier_steps, args.evaluator_steps, args.small_models,
                                       judges=args.judges)
        assets = load_assets(corpus, out / "models", judge_settings, log)
        real_emb = assets.scorer.motion_embeddings(assets.real_features)
        style_aware = None
        if args.style_aware_evaluator:
            style_aware, sa_report = style_aware_scorer(corpus / "humanml3d", out / "models", args.evaluator_steps,
                                                        small=args.small_models, log=log)
            assets.judges["evaluator_style_aware"] = judge_identity(
                out / "models" / STYLE_AWARE_NAME, "evaluator", sa_report, args.evaluator_steps, judge_settings)
        rows = [r for r in TABLE_ROWS if wanted is None or r.key in wanted]
        rows += [r for r in VALIDATION_ROWS if (wanted is None and args.weights_validation) or r.key in (wanted or ())]
        sweep_set = list(sweep_rows(sweep))
        results: dict[str, dict] = {}
        device = None
        progress = Progress(len(rows) + len(sweep_set), "eval", "rows", log=log, every_s=0.0)
        for row in rows + sweep_set:
            if row_weights(settings, row) is None:
                results[row.key] = {"skipped": f"no --weights-{row.adapter} bundle"}
                log(f"row {row.key} ({row.title}): skipped, no --weights-{row.adapter} bundle")
                progress.update(1)
                continue
            cfg = row_config(settings, row)
            log(f"row {row.key} ({row.title}) -> {cfg.out}")
            run(cfg, log=log)
            arrays = read_output(cfg.out)
            manifest = read_json(Path(cfg.out) / "manifest.json", missing_ok=False)
            scores = score_clips(arrays.features, arrays.prompts, arrays.style_labels,
                                 arrays.metrics["foot_skating_ratio"], assets.classifier, assets.scorer, real_emb,
                                 style_aware=style_aware)
            cps = manifest.get("clips_per_actor_s")
            scores["ms_per_clip"] = 1000.0 / cps if cps else None
            device = manifest.get("cluster", {}).get("device", device)
            results[row.key] = scores
            log(f"row {row.key}: " + ", ".join(f"{k} {v:.3f}" for k, v in scores.items() if isinstance(v, float)))
            progress.update(1)
        progress.close()
        if wanted is None or GROUND_TRUTH in wanted:
            prompts = load_prompts("embedded", "test", args.prompts, corpus=str(corpus), log=log)
            by_id = dict(zip(assets.real_ids, assets.real_features))
            pairs = [(by_id[p.id.split("#")[0]], p.text) for p in prompts if p.id.split("#")[0] in by_id]
            gt = score_clips([f for f, _ in pairs], [t for _, t in pairs], [None] * len(pairs),
                             [foot_skating_ratio(features_to_joints(f)) for f, _ in pairs], assets.classifier,
                             assets.scorer, real_emb, style_aware=style_aware)
            for k in ("top1", "top3", "top5"):  # SRA of real clips = the classifier's own held-out accuracy
                if f"heldout_{k}" in assets.classifier_report:
                    gt[f"sra_{k}"] = assets.classifier_report[f"heldout_{k}"]
            results[GROUND_TRUTH] = gt
        ceiling = None
        if wanted is None or CEILING in wanted:
            ceiling = judge_ceiling(assets.scorer, assets.classifier, out / "style_contents", log=log)
            try:  # sized as the rows' FID is: the test set's clips as the reference, a row's clips a draw
                ceiling.update(fid_ceiling(assets.scorer, out / "style_contents_fid", len(assets.real_features),
                                           args.prompts, log=log))
            except ValueError as err:
                log(f"the FID ceiling is skipped: {err}")
            if style_aware is not None:
                ceiling["style_aware"] = judge_ceiling(style_aware, None, out / "style_contents", log=log)
        context = {"corpus": str(corpus), "prompts": args.prompts, "steps": args.steps, "device": device,
                   "w_text": args.w_text, "w_style": args.w_style, "foot_lambda": args.foot_lambda,
                   "guidance_space": args.guidance_space, "guidance_lambda": args.guidance_lambda,
                   "text_guidance_start": args.text_guidance_start, "guidance_window": list(window),
                   "style_cfg": args.style_cfg, "w_text_stylized": args.w_text_stylized,
                   "reference_fit": {"steps": args.reference_fit_steps, "lr": args.reference_fit_lr,
                                     "batch": args.reference_fit_batch, "prompt": args.reference_fit_prompt,
                                     **({"prior": args.reference_fit_prior} if args.reference_fit_prior else {}),
                                     **({"until": args.reference_fit_until} if args.reference_fit_until < 1 else {}),
                                     **({"noisiest": args.reference_fit_noisiest}
                                        if args.reference_fit_noisiest < 1 else {}),
                                     **({"gate": True} if args.reference_fit_gate else {})},
                   "classifier": assets.classifier_report, "evaluator": assets.evaluator_report,
                   "judges": assets.judges,
                   **({"evaluator_style_aware": sa_report} if style_aware is not None else {}),
                   "classifier_heldout_top1": assets.classifier_report.get("heldout_top1"),
                   "weights": args.weights, "weights_nosupcon": args.weights_nosupcon,
                   **({"weights_validation": args.weights_validation} if args.weights_validation else {}),
                   "seconds": round(time.perf_counter() - started, 1)}
        paths = write_report(out, results, rows, sweep_set, context, ceiling=ceiling)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        return 2
    log(f"report: {paths['markdown']} ({time.perf_counter() - started:.0f} s)")
    return 0
