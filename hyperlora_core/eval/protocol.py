"""The paper's evaluation protocol (Table 1 and the Table 3 ablations) as pipeline jobs plus scoring.

Each row of the table is one augment job of the batch pipeline (no second sampler): every test
prompt of the corpus paired with one random style reference of the row's style set
(``pairing="random"``), sampled with the row's adapter and guidance settings. Scoring reads the
row's shards back and measures:

* SRA top-1/3/5 — the style classifier on the generated features against the reference's label;
* R-Precision top-1/2/3 (batches of 32), MM Dist, FID, Diversity — the text–motion evaluator, FID
  against the real test clips;
* FSR — the shards' per-clip foot skating ratio; sampling time per clip from the run manifest.

Rows (docs/design.md §6): 1 full method, 2 without style-encoder guidance, 3 adapter without SupCon,
4 without both — on the seen styles; 5a–5d the same four on the unseen styles (kept out of every
training stage, so they are the held-out quarter); 6 the unstylized backbone; 7 the real clips.
A sweep of the style-guidance step size λ traces SRA against FID.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..data.corpus.captions import caption_action
from ..data.corpus.locomotion import SPECS as _LOCOMOTION_SPECS
from ..data.corpus.styles import VALIDATION_STYLES
from ..diffusion.config import SamplerConfig
from ..fileio import write_text
from ..weights import embedded_sampler
from ..pipeline.config import AugmentConfig
from .metrics import diversity, fid_from_embeddings, matching_score, r_precision, topk_accuracy

R_BATCH = 32


@dataclass(frozen=True)
class EvalRow:
    key: str
    title: str
    # "supcon" (the shipped adapter) | "nosupcon" (the SupCon ablation) | "validation" (a bundle trained with the
    # validation styles held out) | "none" (backbone only)
    adapter: str
    styles: str  # "seen" | "unseen" | "none" | comma-separated style names
    guidance: bool = True
    guidance_lambda: float | None = None  # None: the settings' sampler's (EvalSettings: the embedded bundle's)


TABLE_ROWS: tuple[EvalRow, ...] = (
    EvalRow("1", "HyperLoRA (full)", "supcon", "seen", True),
    EvalRow("2", "w/o style-encoder guidance", "supcon", "seen", False),
    EvalRow("3", "w/o SupCon", "nosupcon", "seen", True),
    EvalRow("4", "w/o guidance, w/o SupCon", "nosupcon", "seen", False),
    EvalRow("5a", "unseen styles: full", "supcon", "unseen", True),
    EvalRow("5b", "unseen styles: w/o guidance", "supcon", "unseen", False),
    EvalRow("5c", "unseen styles: w/o SupCon", "nosupcon", "unseen", True),
    EvalRow("5d", "unseen styles: w/o both", "nosupcon", "unseen", False),
    EvalRow("6", "unstylized backbone (text only)", "none", "none", False),
)
# Not a row of the paper's: the validation styles, each a seen style that a validation recipe (training.recipe
# "embedded-val") keeps out of training, read as row 5a reads the unseen ones; run only with --weights-validation.
VALIDATION_ROWS: tuple[EvalRow, ...] = (
    EvalRow("5v", "validation styles (held out): full", "validation", ",".join(VALIDATION_STYLES), True),
)
GROUND_TRUTH = "7"
CEILING = "ceiling"  # the judges on real stylized clips (eval.ceiling), not a table row


def sweep_rows(lambdas: Sequence[float]) -> tuple[EvalRow, ...]:
    # ASCII title: the plot is drawn with Pillow's default bitmap font, which has no Greek letters.
    return tuple(EvalRow(f"sweep-{lam:g}", f"lambda = {lam:g}", "supcon", "seen", lam > 0, float(lam)) for lam in lambdas)


@dataclass(frozen=True)
class EvalSettings:
    """What every row shares: data, weights, size and sampler steps."""

    out: str = "out/eval"
    corpus: str = "out/corpus"
    weights: str = "embedded"
    weights_nosupcon: str | None = None  # a bundle trained with --recipe embedded-nosupcon; rows 3/4/5c/5d need it
    weights_validation: str | None = None  # a bundle trained with --recipe embedded-val (or a variant); row 5v needs it
    prompts: int = 64
    steps: int = 20
    batch_size: int = 16
    seed: int = 0
    ray_address: str | None = None
    # the shipped embedded bundle's measured sampler (hyperlora_core/weights); the paper's CFG is 7.5 / 1.5, 3-way, f_ψ
    sampler: SamplerConfig = field(default_factory=embedded_sampler)


def row_weights(settings: EvalSettings, row: EvalRow) -> str | None:
    return {"nosupcon": settings.weights_nosupcon, "validation": settings.weights_validation}.get(row.adapter,
                                                                                                settings.weights)


def row_config(settings: EvalSettings, row: EvalRow) -> AugmentConfig:
    """The augment job of one row (its own output folder under ``out/rows``)."""
    sampler = dataclasses.replace(settings.sampler, style_guidance=row.guidance)
    if row.guidance_lambda is not None:
        sampler = dataclasses.replace(sampler, guidance_lambda=max(row.guidance_lambda, 1e-6))
    return AugmentConfig(
        out=f"{settings.out.rstrip('/')}/rows/{row.key}", corpus=settings.corpus, weights=row_weights(settings, row),
        prompt_source="embedded", prompt_split="test", prompts=settings.prompts, variants=1, pairing="random",
        style_source="none" if row.styles == "none" else "embedded",
        style_labels=None if row.styles == "none" else row.styles, steps=settings.steps,
        batch_size=settings.batch_size, shard_size=64, seed=settings.seed, write_features=True,
        cache=f"{settings.out.rstrip('/')}/cache",  # one cache for every row: prompts and references repeat
        ray_address=settings.ray_address, sampler=sampler,
        # The row is scored by the evaluation's own judges afterwards; per-clip scoring inside the
        # actors would only add its time to the row's sampling time per clip.
        scorers="none")


def _retrieval(text_emb: np.ndarray, motion_emb: np.ndarray) -> dict[str, Any]:
    batch = min(R_BATCH, len(text_emb))
    rp = r_precision(text_emb, motion_emb, batch_size=batch, top_k=min(3, batch))
    out = {f"r_precision_top{k + 1}": float(v) for k, v in enumerate(rp)}
    out["r_precision_batch"] = batch
    out["mm_dist"] = matching_score(text_emb, motion_emb)
    return out


def score_clips(features: Sequence[np.ndarray], prompts: Sequence[str], style_labels: Sequence[str | None],
                fsr: Sequence[float], classifier, scorer, real_motion_emb: np.ndarray,
                rng_seed: int = 0, style_aware=None) -> dict[str, Any]:
    """Every metric of one row from its clips (denormalised (T, 263) features) and their prompts/labels; with a
    ``style_aware`` scorer (:mod:`.style_aware`) also its R-Precision and MM Dist, as ``*_style_aware``."""
    motion_emb = scorer.motion_embeddings(list(features))
    text_emb = scorer.text_embeddings(list(prompts))
    out: dict[str, Any] = {"clips": len(features)}
    styled = [i for i, s in enumerate(style_labels) if s is not None and s in classifier.classes]
    if styled:
        probs = classifier.predict([features[i] for i in styled])
        labels = np.array([classifier.classes.index(style_labels[i]) for i in styled])
        out.update({f"sra_{k}": v for k, v in topk_accuracy(probs, labels, ks=(1, 3, 5)).items()})
        out["sra_n"] = len(styled)
        out["sra_by_style"] = sra_by_style(probs, labels, classifier.classes)
        by_content = sra_by_content(probs, labels, [prompts[i] for i in styled])
        if by_content:
            out["sra_by_content"] = by_content
    out.update(_retrieval(text_emb, motion_emb))
    if style_aware is not None:
        sa = _retrieval(np.asarray(style_aware.text_embeddings(list(prompts))),
                        np.asarray(style_aware.motion_embeddings(list(features))))
        out.update({f"{k}_style_aware": sa[k] for k in ("r_precision_top3", "mm_dist")})
    out["fid"] = fid_from_embeddings(motion_emb, real_motion_emb)
    pairs = min(300, len(motion_emb) - 1)
    out["diversity"] = diversity(motion_emb, pairs=pairs, rng=np.random.default_rng(rng_seed)) if pairs > 1 else None
    out["fsr"] = float(np.nanmean(np.asarray(fsr, dtype=np.float64)))
    return out


def sra_by_style(probs: np.ndarray, labels: np.ndarray, classes: Sequence[str]) -> dict[str, dict[str, Any]]:
    """SRA per reference style: its clips, top-1 / top-5, and the style the classifier most often ranks first for
    them, so a row's mean can be read as which styles come through and which become another."""
    out = {}
    for lab in sorted(set(labels.tolist())):
        rows = labels == lab
        acc = topk_accuracy(probs[rows], labels[rows], ks=(1, 5))
        picks = np.bincount(np.argmax(probs[rows], axis=1), minlength=len(classes))
        out[classes[lab]] = {"n": int(rows.sum()), "top1": acc["top1"], "top5": acc["top5"],
                             "most_picked": classes[int(np.argmax(picks))],
                             "most_picked_share": float(picks.max() / rows.sum())}
    return out


LOCOMOTION_ACTIONS = frozenset(spec.name for spec in _LOCOMOTION_SPECS)


def sra_by_content(probs: np.ndarray, labels: np.ndarray, prompts: Sequence[str]) -> dict[str, dict[str, Any]]:
    """SRA split by what the prompt asks for, where it is an embedded-corpus caption: locomotion, or in place
    (gestures, jumps, idling). The style classifier learnt its styles on locomotion, and on real styled clips doing
    gestures it recognises fewer (docs/fidelity.md, "The judges' ceiling"), so the two halves have other ceilings.
    Empty when no prompt is a corpus caption (real HumanML3D)."""
    kinds = []
    for prompt in prompts:
        action = caption_action(prompt)
        kinds.append(None if action is None else "locomotion" if action in LOCOMOTION_ACTIONS else "in place")
    out = {}
    for kind in ("locomotion", "in place"):
        rows = np.array([k == kind for k in kinds])
        if rows.any():
            out[kind] = {"n": int(rows.sum()), **topk_accuracy(probs[rows], labels[rows], ks=(1, 5))}
    if out:
        out["unmatched"] = {"n": sum(k is None for k in kinds)}
    return out


def format_by_content(results: dict[str, dict[str, Any]]) -> str:
    """The locomotion / in-place SRA of every row that has it, as one Markdown table (empty when none has)."""
    lines = []
    for key, r in results.items():
        by = r.get("sra_by_content")
        if not by:
            continue
        cells = []
        for kind in ("locomotion", "in place"):
            v = by.get(kind)
            cells += [str(v["n"]), f"{100 * v['top1']:.1f}", f"{100 * v['top5']:.1f}"] if v else ["0", "—", "—"]
        lines.append(f"| {key} | " + " | ".join(cells) + f" | {by.get('unmatched', {}).get('n', 0)} |")
    if not lines:
        return ""
    return "\n".join(["| row | locomotion clips | top-1 % | top-5 % | in-place clips | top-1 % | top-5 % | prompts not a "
                      "corpus caption |", "|---|---|---|---|---|---|---|---|", *lines])


def format_by_style(results: dict[str, dict[str, Any]]) -> str:
    """The per-style SRA of every row that has one, as Markdown (empty when none has)."""
    lines = []
    for key, r in results.items():
        by = r.get("sra_by_style")
        if not by:
            continue
        lines += [f"Row {key}:", "", "| reference style | clips | SRA top-1 % | SRA top-5 % | ranked first most often |",
                  "|---|---|---|---|---|"]
        lines += [f"| {name} | {v['n']} | {100 * v['top1']:.1f} | {100 * v['top5']:.1f} | {v['most_picked']} "
                  f"({100 * v['most_picked_share']:.0f} %) |" for name, v in by.items()]
        lines.append("")
    return "\n".join(lines)


def _with_interval(p: float | None, n: int | None) -> str:
    """A proportion as a percentage with its normal-approximation 95% interval over ``n`` clips."""
    if p is None:
        return "—"
    if not n:
        return f"{100 * p:.1f}"
    half = 1.96 * (p * (1 - p) / n) ** 0.5
    return f"{100 * p:.1f} ± {100 * half:.1f}"


def format_table(results: dict[str, dict[str, Any]], rows: Sequence[EvalRow]) -> str:
    """The Markdown table of the report: one line per row that ran."""
    head = ("| row | method | SRA top-1 % | SRA top-3 % | SRA top-5 % (95% CI) | R-Prec top-3 | MM Dist | FID | "
            "Diversity | FSR | ms/clip |")
    lines = [head, "|" + "---|" * 11]
    titles = {r.key: r.title for r in rows}
    titles[GROUND_TRUTH] = "real clips (ground truth)"

    def num(v, fmt):
        return "—" if v is None else format(v, fmt)

    for key, r in results.items():
        if "skipped" in r:
            lines.append(f"| {key} | {titles.get(key, key)} | skipped: {r['skipped']} ||||||||||")
            continue
        sra1 = r.get("sra_top1")
        sra3 = r.get("sra_top3")
        lines.append(
            f"| {key} | {titles.get(key, key)} | {num(None if sra1 is None else 100 * sra1, '.1f')} | "
            f"{num(None if sra3 is None else 100 * sra3, '.1f')} | {_with_interval(r.get('sra_top5'), r.get('sra_n'))} | "
            f"{num(r.get('r_precision_top3'), '.3f')} | "
            f"{num(r.get('mm_dist'), '.3f')} | {num(r.get('fid'), '.3f')} | {num(r.get('diversity'), '.3f')} | "
            f"{num(r.get('fsr'), '.3f')} | {num(r.get('ms_per_clip'), '.0f')} |")
    return "\n".join(lines)


def write_json(path, doc: Any) -> None:
    write_text(path, json.dumps(doc, indent=1, sort_keys=True, default=float) + "\n")
