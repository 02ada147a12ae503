"""The judges on real stylized clips: how much R-Precision and SRA a stylizer that is exactly right gets.

The text–motion evaluator is trained on the corpus's HumanML3D-layout clips, all of them Neutral, and the
style classifier on the 100STYLE-layout clips, all of them locomotion. Real clips of the seen styles
performing other actions (:mod:`hyperlora_core.data.corpus.style_contents`, captioned clip by clip) are
motion whose content and style are both right by construction. Scored as the protocol scores a row, they say:

- R-Precision of the styled clips against that of the Neutral clips of the same actions: their ratio is
  the highest a faithful stylizer can reach for the report's "stylized / backbone" ratio (row 1 / row 6);
- SRA on content the classifier never saw;
- FID of the styled clips against Neutral ones, beside that of other Neutral clips (:func:`fid_ceiling`): the
  highest stylized / backbone FID ratio a faithful stylizer is held to on this evaluator.

docs/design.md §6 ("The judges' ceiling").
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..data import Style100
from ..data.corpus.style_contents import ID_OFFSET, write_style_contents
from ..data.humanml3d import read_caption_file
from ..data.report import ReadReport
from ..errors import InputError
from .evaluator_train import Pairs
from .metrics import fid_from_embeddings, matching_score, r_precision, topk_accuracy
from .protocol import R_BATCH

NEUTRAL = "Neutral"


def style_content_pairs(folder: str | Path) -> Pairs:
    """Every clip of a style-contents folder in id order, named ``<style>/<id>``, with all its captions."""
    folder = Path(folder)
    pairs = Pairs([], [], [])
    for clip in sorted(Style100(folder), key=lambda c: int(c.id)):
        path = folder / "texts" / f"{clip.id}.txt"
        caps = [c.text for c in read_caption_file(path, ReadReport(), strict=True)] if path.is_file() else []
        if not caps:
            raise InputError(str(path), "a style-contents clip without a caption", expected="caption lines",
                             found="no file" if not path.is_file() else "no lines")
        pairs.names.append(f"{clip.style}/{clip.id}")
        pairs.motions.append(clip.features)
        pairs.captions.append(caps)
    return pairs


def styled_clips(folder: str | Path) -> tuple[list[np.ndarray], list[str], list[str]]:
    """Every clip of a style-contents folder: (features, first caption, style), in id order."""
    pairs = style_content_pairs(folder)
    return pairs.motions, [caps[0] for caps in pairs.captions], [name.split("/")[0] for name in pairs.names]


def retrieval_hits(text_emb: np.ndarray, motion_emb: np.ndarray, repeats: int, seed: int) -> float:
    """R-Precision top-3 averaged over ``repeats`` random orders of the pairs (a different batching each)."""
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(repeats):
        order = rng.permutation(len(text_emb))
        values.append(float(r_precision(text_emb[order], motion_emb[order], batch_size=R_BATCH, top_k=3)[2]))
    return float(np.mean(values))


def judge_ceiling(scorer, classifier, folder: str | Path, per_style: int = R_BATCH, repeats: int = 20, seed: int = 0,
                  max_frames: int = 196, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Score the seen styles' clips on gesture content (written to ``folder`` if it is not there yet).

    R-Precision needs a full batch per group, so ``per_style`` is at least 32: each style's clips form one
    batch (its own R-Precision), the Neutral clips one, and all non-Neutral clips are scored together over
    ``repeats`` random batchings. SRA counts the classifier's classes only; ``classifier=None`` skips it (a second
    evaluator scored on the same clips needs no second classifier pass).
    """
    if per_style < R_BATCH:
        raise ValueError(f"per_style: expected at least {R_BATCH} (one R-Precision batch a style), found {per_style}")
    write_style_contents(folder, per_style=per_style)
    feats, texts, styles = styled_clips(folder)
    feats = [f[:max_frames] for f in feats]
    motion = np.asarray(scorer.motion_embeddings(feats), dtype=np.float64)
    text = np.asarray(scorer.text_embeddings(texts), dtype=np.float64)
    style_arr = np.asarray(styles)
    if NEUTRAL not in set(styles):
        raise InputError(str(folder), "no Neutral clips to compare the styled ones with", field="styles",
                         expected=NEUTRAL, found=", ".join(sorted(set(styles))))
    neutral = style_arr == NEUTRAL
    out: dict[str, Any] = {"clips_styled": int((~neutral).sum()), "clips_neutral": int(neutral.sum()),
                           "repeats": repeats}
    out["r_precision_top3_neutral"] = retrieval_hits(text[neutral], motion[neutral], repeats, seed)
    out["r_precision_top3_styled"] = retrieval_hits(text[~neutral], motion[~neutral], repeats, seed)
    out["ratio"] = out["r_precision_top3_styled"] / out["r_precision_top3_neutral"]
    out["mm_dist_neutral"] = matching_score(text[neutral], motion[neutral])
    out["mm_dist_styled"] = matching_score(text[~neutral], motion[~neutral])
    out["per_style"] = {s: retrieval_hits(text[style_arr == s], motion[style_arr == s], repeats, seed)
                        for s in sorted(set(styles))}
    known = [] if classifier is None else [i for i, s in enumerate(styles) if s in classifier.classes and s != NEUTRAL]
    if known:
        probs = classifier.predict([feats[i] for i in known])
        labels = np.array([classifier.classes.index(styles[i]) for i in known])
        out.update({f"sra_{k}": v for k, v in topk_accuracy(probs, labels, ks=(1, 3, 5)).items()})
        out["sra_n"] = len(known)
    log(f"judges on real styled gestures: R-Prec top-3 {out['r_precision_top3_styled']:.3f} styled vs "
        f"{out['r_precision_top3_neutral']:.3f} Neutral (ratio {out['ratio']:.2f})"
        + (f", SRA top-5 {out['sra_top5']:.3f}" if known else ""))
    return out


def fid_ceiling(scorer, folder: str | Path, n_reference: int, n_generated: int, repeats: int = 10, seed: int = 0,
                max_frames: int = 196, log: Callable[[str], None] = print) -> dict[str, Any]:
    """FID of real styled clips against real Neutral ones, beside that of other Neutral clips of the same actions.

    A row's FID compares its clips with the Neutral test set, so stylized / backbone asks how far style moves
    clips from Neutral on this evaluator. Each of ``repeats`` draws takes ``n_reference`` Neutral clips as the
    reference (the test set's size) and scores ``n_generated`` other Neutral clips and ``n_generated`` styled
    ones against it (a row's size: FID's small-sample bias is then the same on both sides of the ratio). The
    folder holds ``n_reference + n_generated`` clips of every seen style, Neutral included.
    """
    per_style = n_reference + n_generated
    if n_reference < 2 or n_generated < 2 or repeats < 1 or per_style > ID_OFFSET:
        raise ValueError(f"n_reference, n_generated, repeats: expected at least 2, 2 and 1, at most {ID_OFFSET} clips "
                         f"together, found {n_reference}, {n_generated} and {repeats}")
    write_style_contents(folder, per_style=per_style)
    feats, _, styles = styled_clips(folder)
    neutral_idx = [i for i, s in enumerate(styles) if s == NEUTRAL]
    styled_idx = [i for i, s in enumerate(styles) if s != NEUTRAL]
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(repeats):
        order = rng.permutation(neutral_idx)
        draws.append((order[:n_reference], order[n_reference:], rng.choice(styled_idx, n_generated, replace=False)))
    # Only the clips some draw uses are embedded: the styled pool is 19 times the Neutral one.
    used = sorted({int(i) for draw in draws for part in draw for i in part})
    # (FID reads them as float64 whatever the scorer returns.)
    emb = dict(zip(used, np.asarray(scorer.motion_embeddings([feats[i][:max_frames] for i in used]))))

    def rows(idx) -> np.ndarray:
        return np.stack([emb[int(i)] for i in idx])

    neutral = [fid_from_embeddings(rows(ref), rows(other)) for ref, other, _ in draws]
    styled = [fid_from_embeddings(rows(ref), rows(sty)) for ref, _, sty in draws]
    out = {"fid_reference": n_reference, "fid_generated": n_generated, "fid_repeats": repeats,
           "fid_neutral": float(np.mean(neutral)), "fid_neutral_sd": float(np.std(neutral)),
           "fid_styled": float(np.mean(styled)), "fid_styled_sd": float(np.std(styled))}
    out["fid_ratio"] = out["fid_styled"] / out["fid_neutral"] if out["fid_neutral"] > 0 else float("nan")
    log(f"judges on real styled gestures: FID {out['fid_styled']:.3f} styled vs {out['fid_neutral']:.3f} Neutral "
        f"against {n_reference} Neutral clips (ratio {out['fid_ratio']:.2f})")
    return out


def ceiling_lines(c: dict[str, Any], stylized_ratio: float | None, stylized_fid_ratio: float | None = None) -> list[str]:
    """The report's section on the judges' ceiling."""
    lines = ["## The judges on real stylized clips (the ceiling)", "",
             f"{c['clips_styled']} real clips of the seen styles on gesture content and {c['clips_neutral']} "
             "Neutral clips of the same actions (`data/corpus/style_contents.py`), each captioned; R-Precision "
             f"top-3 averaged over {c['repeats']} random batchings of 32.", "",
             "| clips | R-Prec top-3 | MM Dist |", "|---|---|---|",
             f"| Neutral | {c['r_precision_top3_neutral']:.3f} | {c['mm_dist_neutral']:.3f} |",
             f"| styled | {c['r_precision_top3_styled']:.3f} | {c['mm_dist_styled']:.3f} |", "",
             f"A stylizer whose clips were exactly these would score {c['ratio']:.2f}× the Neutral R-Precision"
             + (f"; row 1 scores {stylized_ratio:.2f}× the backbone's." if stylized_ratio is not None else ".")]
    if "sra_top5" in c:
        lines.append(f"The classifier, trained on locomotion, recognises these styles on gestures: SRA top-1 "
                     f"{100 * c['sra_top1']:.1f} %, top-5 {100 * c['sra_top5']:.1f} % of {c['sra_n']} clips.")
    if "fid_ratio" in c:
        lines += ["", f"FID against {c['fid_reference']} other Neutral clips of the same actions (the test set's "
                  f"size), {c['fid_generated']} clips a draw (a row's size), mean ± sd over {c['fid_repeats']} "
                  f"draws: Neutral clips {c['fid_neutral']:.3f} ± {c['fid_neutral_sd']:.3f}, styled clips "
                  f"{c['fid_styled']:.3f} ± {c['fid_styled_sd']:.3f}. A stylizer whose clips were exactly these "
                  f"would score {c['fid_ratio']:.1f}× the backbone's FID"
                  + (f"; row 1 scores {stylized_fid_ratio:.1f}×." if stylized_fid_ratio is not None else ".")]
    lines += ["", "| style | R-Prec top-3 |", "|---|---|"]
    lines += [f"| {s} | {v:.3f} |" for s, v in sorted(c["per_style"].items(), key=lambda kv: -kv[1])]
    return lines + [""]

