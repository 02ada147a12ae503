"""The evaluation report: Markdown with the table and the paper's directions checked, JSON, the λ-sweep plot."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from ..viz.plot import scatter_plot
from ..fileio import write_text
from .ceiling import ceiling_lines
from .protocol import EvalRow, format_by_content, format_by_style, format_table, write_json


def _get(results: dict, key: str, metric: str):
    r = results.get(key) or {}
    return r.get(metric)


def _over_backbone(results: dict, metric: str) -> float | None:
    """Row 1's ``metric`` over row 6's (the backbone's), or None without both or with a zero backbone."""
    a, b = _get(results, "1", metric), _get(results, "6", metric)
    return a / b if a is not None and b else None


def directions(results: dict[str, dict[str, Any]], ceiling: dict[str, Any] | None = None) -> list[str]:
    """The paper's claims, each stated with the measured numbers and whether it holds here."""
    lines = []

    def claim(text: str, a_key: str, b_key: str, metric: str) -> None:
        """The paper's claim that ``metric`` is higher in row ``a_key`` than in row ``b_key``."""
        a, b = _get(results, a_key, metric), _get(results, b_key, metric)
        if a is None or b is None:
            lines.append(f"- {text}: not measured (rows {a_key}/{b_key} missing)")
            return
        holds = a > b
        lines.append(f"- {text}: {metric} {a:.3f} (row {a_key}) vs {b:.3f} (row {b_key}) — "
                     f"{'holds' if holds else 'does NOT hold'} here")

    claim("style-encoder guidance raises SRA", "1", "2", "sra_top1")
    claim("guidance costs some FID", "1", "2", "fid")
    claim("SupCon helps on unseen styles", "5a", "5c", "sra_top1")
    claim("SupCon helps on seen styles too (the paper: less than on unseen)", "1", "3", "sra_top1")
    rp, base = _get(results, "1", "r_precision_top3"), _get(results, "6", "r_precision_top3")
    if rp is not None and base is not None:
        lines.append(f"- stylized R-Precision stays near the backbone's: top-3 {rp:.3f} (row 1) vs {base:.3f} "
                     f"(row 6), ratio {rp / base if base else float('nan'):.2f}"
                     + (f"; real stylized clips score {ceiling['ratio']:.2f}× real Neutral ones on this evaluator "
                        "(the ceiling, below)" if ceiling else ""))
    fid, base_fid = _get(results, "1", "fid"), _get(results, "6", "fid")
    if fid is not None and base_fid:
        lines.append(f"- stylized FID against the backbone's: {fid:.3f} (row 1) vs {base_fid:.3f} (row 6), ratio "
                     f"{fid / base_fid:.1f}"
                     + (f"; real styled clips score {ceiling['fid_ratio']:.1f}× real Neutral ones against Neutral "
                        "clips on this evaluator (the ceiling, below)" if ceiling and "fid_ratio" in ceiling else ""))
    return lines


def style_aware_lines(results: dict[str, dict[str, Any]], ceiling: dict[str, Any] | None) -> list[str]:
    """The section of the style-aware evaluator's R-Precision (rows scored with it), or nothing."""
    rows = [(k, r) for k, r in results.items() if r.get("r_precision_top3_style_aware") is not None]
    if not rows:
        return []
    lines = ["## R-Precision from the style-aware evaluator", "",
             "The text–motion evaluator trained also on the seen styles performing gestures (`eval/style_aware.py`), "
             "beside the evaluator of the table above.", "",
             "| row | R-Prec top-3, style-aware | MM Dist, style-aware | R-Prec top-3, the table's |", "|---|---|---|---|"]
    lines += [f"| {k} | {r['r_precision_top3_style_aware']:.3f} | {r['mm_dist_style_aware']:.3f} | "
              f"{r['r_precision_top3']:.3f} |" for k, r in rows]
    rp, base = _get(results, "1", "r_precision_top3_style_aware"), _get(results, "6", "r_precision_top3_style_aware")
    sa = (ceiling or {}).get("style_aware")
    lines.append("")
    if rp is not None and base:
        lines.append(f"Row 1 / row 6: {rp / base:.2f}×"
                     + (f"; real styled gestures / real Neutral ones: {sa['ratio']:.2f}× (the ceiling on this evaluator)."
                        if sa else "."))
    elif sa:
        lines.append(f"Real styled gestures / real Neutral ones: {sa['ratio']:.2f}× (the ceiling on this evaluator).")
    return lines + [""]


def sampler_sentence(context: dict[str, Any]) -> str:
    """The sampler the rows ran with, as one sentence (empty when the context does not record it), so a report
    copied out of its folder still says which dials produced it."""
    if "w_text" not in context:
        return ""
    start, end = context.get("guidance_window", (0.0, 1.0))
    window = "every step" if (start, end) == (0.0, 1.0) else f"steps {start:g}-{end:g} of the reverse process"
    paper = context.get("style_cfg", "paper") == "paper"
    weights = (f"w_text {context['w_text']:g}, w_style {context['w_style']:g}" if paper
               else f"w_text {context['w_text']:g} inside the stylized model (style_cfg stylized)"
               if context.get("w_text_stylized") is None
               else f"w_text {context['w_text_stylized']:g} inside the stylized model for the style rows (style_cfg "
                    f"stylized), {context['w_text']:g} for rows without a style")
    return (f" Sampler: {weights}; style guidance in "
            f"{context['guidance_space']} space, λ {context['guidance_lambda']:g}, {window}; foot guidance λ "
            f"{context['foot_lambda']:g}; text CFG from {context['text_guidance_start']:g} of the process."
            + _fit_sentence(context.get("reference_fit")))


def _fit_sentence(fit: dict[str, Any] | None) -> str:
    if not fit or not fit.get("steps"):
        return ""
    return (f" FiLM factors fitted to each reference at sampling time ({fit['steps']} Adam steps, lr {fit['lr']:g}, "
            f"{fit['batch']} draws a step"
            + (f" from the noisiest {fit['noisiest']:g} of the timesteps" if fit.get("noisiest", 1) < 1 else "")
            + f", {_FIT_TEXT[fit.get('prompt', 'empty')]}"
            + (f", pulled towards f_ψ's factors at μ {fit['prior']:g}" if fit.get("prior") else "")
            + (f", read at the first {fit['until']:g} of the reverse steps and f_ψ's tables after"
               if fit.get("until", 1) < 1 else "")
            + "; not the paper's feed-forward f_ψ)"
            + (", only for references outside the styles f_ψ trained on: those inside keep f_ψ's factors"
               if fit.get("gate") else "") + ".")


_FIT_TEXT = {"empty": "under the empty prompt", "caption": "under the reference's caption"}


def judges_sentence(judges: dict[str, Any] | None) -> str:
    """Which judges scored the report: two reports compare only where these match."""
    if not judges:
        return ""
    parts = []
    for kind, label in (("classifier", "classifier"), ("evaluator", "evaluator"),
                        ("evaluator_style_aware", "style-aware evaluator")):
        j = judges.get(kind)
        if j:
            origin = "shipped" if j.get("source") == "shipped" else "trained here"
            parts.append(f"{label} {origin} ({j.get('steps')} steps, weights sha256 {str(j.get('sha256'))[:12]})")
    return f" Judges: {', '.join(parts)}." if parts else ""


def write_report(out: str | Path, results: dict[str, dict[str, Any]], rows: Sequence[EvalRow],
                 sweep: Sequence[EvalRow], context: dict[str, Any],
                 ceiling: dict[str, Any] | None = None) -> dict[str, str]:
    out = Path(out)
    table_rows = {k: v for k, v in results.items() if not k.startswith("sweep-")}
    md = ["# Evaluation report", "",
          f"Corpus `{context.get('corpus')}`, {context.get('prompts')} test prompts per row, each paired with a "
          f"random style reference of the row's style set; {context.get('steps')} DDIM steps. Metrics: SRA from the "
          f"style classifier (held-out accuracy on real clips: top-1 {context.get('classifier_heldout_top1')}), "
          f"R-Precision / MM Dist / FID / Diversity from the text–motion evaluator trained on the corpus (its own "
          f"scale: not comparable with the paper's T2M numbers), FSR from the shards, ms/clip = sampling time per "
          f"clip on {context.get('device', 'this machine')}.{judges_sentence(context.get('judges'))}"
          f"{sampler_sentence(context)}", "",
          format_table(table_rows, rows), "", "## The paper's directions, measured", "", *directions(results, ceiling), ""]
    if ceiling is not None:
        md += ceiling_lines(ceiling, _over_backbone(results, "r_precision_top3"), _over_backbone(results, "fid"))
    md += style_aware_lines(results, ceiling)
    by_content = format_by_content(results)
    if by_content:
        md += ["## SRA by what the prompt asks for", "",
               "The style classifier learnt its styles on locomotion. A row's clips split by their prompt's corpus "
               "action: locomotion, or in place (gestures, jumps, idling), where real styled clips are recognised "
               "less often too (the ceiling section, when it runs).", "", by_content, ""]
    by_style = format_by_style(results)  # the sweep rows too: which styles a larger λ moves
    if by_style:
        md += ["## SRA by reference style", "", by_style]
    paths = {"markdown": str(out / "report.md"), "json": str(out / "report.json")}
    # A sweep row missing either number is left out of both the plot and its labels, so the two stay aligned.
    measured = [(s.title, results.get(s.key) or {}) for s in sweep]
    measured = [(title, r) for title, r in measured if r.get("fid") is not None and r.get("sra_top1") is not None]
    points = [(r["fid"], 100 * r["sra_top1"]) for _, r in measured]
    if points:
        labels = [title for title, _ in measured]
        scatter_plot(points, labels, out / "sra_vs_fid.png", xlabel="FID", ylabel="SRA top-1 %",
                     title="style guidance step size sweep")
        paths["plot"] = str(out / "sra_vs_fid.png")
        md += ["## SRA against FID as the style-guidance step size λ sweeps", "", "![sweep](sra_vs_fid.png)", ""]
        md += ["| λ | SRA top-1 % | FID |", "|---|---|---|"]
        md += [f"| {lab} | {y:.1f} | {x:.3f} |" for (x, y), lab in zip(points, labels)]
    write_text(out / "report.md", "\n".join(md) + "\n")
    write_json(out / "report.json", {"results": results, "context": context, **({"ceiling": ceiling} if ceiling else {})})
    return paths
