"""The encoder probe: does the style encoder f_θ's embedding carry a style the adapter never trained on?
(docs/fidelity.md, "Where an unseen style is lost: the encoder or the hypernetwork")

The ladder (eval/ladder.py) shows unseen styles gone already at the teacher-forced x̂0 with the adapter. Two
parts sit before that rung: f_θ, which reads the reference, and f_ψ, which turns its embedding into FiLM
updates. This probe reads f_θ alone. It fits a ridge regression from the embedding s = f_θ(reference) to the
physical style statistics (motion/style_stats.py) of the same clip, on the styles the adapter trained on
(Neutral included), then predicts the held-out styles' statistics from their embeddings. For each style and each
statistic its corpus moves clearly (by more than ``min_effect_std`` Neutral standard deviations), the row holds

    (mean predicted statistic of the style − of Neutral) ÷ (mean true statistic of the style − of Neutral)

1 means the embedding carries that part of the style linearly, as far as the seen styles teach a linear read-out
to look; 0 means it reads as Neutral. Fitted styles are in-sample (near 1 by construction); the held-out rows are
the evidence. Beside each row: the fitted style whose mean embedding is nearest (cosine), which is where f_ψ meets
the held-out style.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..data import Style100
from ..errors import InputError
from ..motion.recover import features_to_joints
from ..motion.style_stats import STATISTICS, style_statistics

__all__ = ["encoder_probe", "encoder_probe_markdown"]

Embed = Callable[[Sequence[np.ndarray]], np.ndarray]


def _ratios(stats: np.ndarray, pred: np.ndarray, labels: np.ndarray, style: str, neutral_std: np.ndarray,
            min_effect_std: float) -> dict[str, float]:
    m, n = labels == style, labels == "Neutral"
    true = stats[m].mean(0) - stats[n].mean(0)
    got = pred[m].mean(0) - pred[n].mean(0)
    names = list(STATISTICS)
    return {names[j]: float(got[j] / true[j]) for j in range(len(names))
            if abs(true[j]) > min_effect_std * max(float(neutral_std[j]), 1e-9)}


def encoder_probe(embed: Embed, style_dir, held_out: Sequence[str], contents: Sequence[str] = ("FW", "BW", "SW"),
                  frames: int = 196, ridge: float = 1e-2, min_effect_std: float = 3.0) -> dict:
    """Fit the read-out on every style of ``style_dir`` not in ``held_out`` and report every style (see the module
    docstring). ``embed`` maps denormalised ``(T, 263)`` clips to ``[N, S]`` embeddings (``encode_style_refs``
    of a bundle, in practice)."""
    ds = Style100(style_dir)
    clips, labels = [], []
    for clip in ds:
        if clip.content in contents:
            clips.append(clip.features[:frames])
            labels.append(clip.style)
    labels_a = np.array(labels)
    held = set(held_out)
    if "Neutral" in held:
        raise InputError(str(style_dir), "the encoder probe measures against Neutral, so it cannot hold it out",
                         field="held_out", expected="styles other than Neutral", found="Neutral")
    missing = sorted(held - set(labels))
    if missing or "Neutral" not in labels:
        name = missing[0] if missing else "Neutral"
        raise InputError(str(style_dir), "no walking clips of a style the encoder probe needs", field=name,
                         expected=f"clips with content in {list(contents)}", found="none")
    emb = np.concatenate([np.asarray(embed(clips[i:i + 32]), dtype=np.float64) for i in range(0, len(clips), 32)])
    stats = np.array([list(style_statistics(features_to_joints(c)).values()) for c in clips])
    fit = np.array([s not in held for s in labels])
    x = np.c_[emb, np.ones(len(emb))]
    # Ridge on the fitted styles only; the bias column is penalised too, which at 1e-2 changes nothing measurable.
    w = np.linalg.solve(x[fit].T @ x[fit] + ridge * np.eye(x.shape[1]), x[fit].T @ stats[fit])
    pred = x @ w
    neutral_std = stats[labels_a == "Neutral"].std(0)
    fitted_styles = sorted(set(labels_a[fit]))
    centroids = {s: emb[labels_a == s].mean(0) for s in fitted_styles}
    rows = []
    for style in sorted(set(labels), key=lambda s: (s in held, s)):
        if style == "Neutral":
            continue
        c = emb[labels_a == style].mean(0)
        near = max(((float(c @ v / (np.linalg.norm(c) * np.linalg.norm(v) + 1e-12)), s)
                    for s, v in centroids.items() if s != style))
        rows.append({"style": style, "held_out": style in held, "clips": int((labels_a == style).sum()),
                     "ratio": _ratios(stats, pred, labels_a, style, neutral_std, min_effect_std),
                     "nearest_fitted": near[1], "nearest_cosine": near[0]})
    held_ratios = [v for r in rows if r["held_out"] for v in r["ratio"].values()]
    return {"rows": rows, "held_out": sorted(held), "fitted": fitted_styles, "ridge": ridge,
            "min_effect_std": min_effect_std, "contents": list(contents),
            "held_out_median_ratio": float(np.median(held_ratios)) if held_ratios else None,
            # the median hides a read-out that overshoots one style and inverts another, so the share in band too
            "held_out_share_in_band": (float(np.mean([0.5 <= v <= 1.5 for v in held_ratios]))
                                       if held_ratios else None)}


def encoder_probe_markdown(report: dict) -> str:
    names = [n for n in STATISTICS if any(n in r["ratio"] for r in report["rows"])]
    lines = ["| style | clips | " + " | ".join(names) + " | nearest fitted style (cosine) |",
             "|---|---|" + "---|" * len(names) + "---|"]
    for r in report["rows"]:
        cells = [f"{r['ratio'][n]:+.2f}" if n in r["ratio"] else "" for n in names]
        tag = f"{r['style']} (held out)" if r["held_out"] else r["style"]
        lines.append(f"| {tag} | {r['clips']} | " + " | ".join(cells)
                     + f" | {r['nearest_fitted']} ({r['nearest_cosine']:.2f}) |")
    med = report["held_out_median_ratio"]
    share = "—" if med is None else f"{100 * report['held_out_share_in_band']:.0f} %"
    lines += ["", f"Ridge read-out (λ {report['ridge']:g}) from f_θ's embedding to the style statistics, fitted on "
              f"{len(report['fitted'])} styles (Neutral included), walks only ({', '.join(report['contents'])}). "
              "A cell is (predicted − Neutral's) ÷ (true − Neutral's) for a statistic the style moves by more than "
              f"{report['min_effect_std']:g} Neutral standard deviations. Held out: {', '.join(report['held_out'])}; "
              f"their median ratio {'—' if med is None else f'{med:+.2f}'}, {share} of their cells within "
              "0.5-1.5. Fitted rows are in-sample."]
    return "\n".join(lines) + "\n"
