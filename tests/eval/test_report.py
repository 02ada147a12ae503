"""The evaluation report as a reader sees it: report.md pinned line by line for a fixed set of rows, report.json's
content, and each of the paper's directions in both outcomes."""
from __future__ import annotations

import json

from hyperlora_core.eval.protocol import TABLE_ROWS, sweep_rows
from hyperlora_core.eval.report import directions, write_report

RESULTS = {
    "1": {"sra_top1": 0.75, "sra_top3": 0.875, "sra_top5": 0.9375, "sra_n": 16, "r_precision_top3": 0.5, "mm_dist": 1.0,
          "fid": 0.3, "diversity": 1.2, "fsr": 0.0625, "ms_per_clip": 480.0},
    "2": {"sra_top1": 0.5, "sra_top3": 0.75, "sra_top5": 0.875, "sra_n": 16, "r_precision_top3": 0.5625, "mm_dist": 0.9,
          "fid": 0.25, "diversity": 1.1, "fsr": 0.05, "ms_per_clip": 400.0},
    "3": {"skipped": "no --weights-nosupcon bundle"},
    "5a": {"sra_top1": 0.125, "sra_top3": 0.25, "sra_top5": 0.5, "sra_n": 16, "r_precision_top3": 0.5, "mm_dist": 1.0,
           "fid": 0.5, "diversity": 1.0, "fsr": 0.05, "ms_per_clip": 450.0},
    "6": {"r_precision_top3": 0.75, "mm_dist": 0.5, "fid": 0.2, "diversity": 1.3, "fsr": 0.04, "ms_per_clip": 300.0},
    "sweep-0": {"sra_top1": 0.5, "fid": 0.25}, "sweep-1": {"sra_top1": 0.75, "fid": 0.3},
}
CONTEXT = {"corpus": "c", "prompts": 16, "steps": 20, "device": "cpu", "classifier_heldout_top1": 0.96}

EXPECTED = """# Evaluation report

Corpus `c`, 16 test prompts per row, each paired with a random style reference of the row's style set; 20 DDIM steps. \
Metrics: SRA from the style classifier (held-out accuracy on real clips: top-1 0.96), R-Precision / MM Dist / FID / \
Diversity from the text–motion evaluator trained on the corpus (its own scale: not comparable with the paper's T2M \
numbers), FSR from the shards, ms/clip = sampling time per clip on cpu.

| row | method | SRA top-1 % | SRA top-3 % | SRA top-5 % (95% CI) | R-Prec top-3 | MM Dist | FID | Diversity | FSR | ms/clip |
|---|---|---|---|---|---|---|---|---|---|---|
| 1 | HyperLoRA (full) | 75.0 | 87.5 | 93.8 ± 11.9 | 0.500 | 1.000 | 0.300 | 1.200 | 0.062 | 480 |
| 2 | w/o style-encoder guidance | 50.0 | 75.0 | 87.5 ± 16.2 | 0.562 | 0.900 | 0.250 | 1.100 | 0.050 | 400 |
| 3 | w/o SupCon | skipped: no --weights-nosupcon bundle ||||||||||
| 5a | unseen styles: full | 12.5 | 25.0 | 50.0 ± 24.5 | 0.500 | 1.000 | 0.500 | 1.000 | 0.050 | 450 |
| 6 | unstylized backbone (text only) | — | — | — | 0.750 | 0.500 | 0.200 | 1.300 | 0.040 | 300 |

## The paper's directions, measured

- style-encoder guidance raises SRA: sra_top1 0.750 (row 1) vs 0.500 (row 2) — holds here
- guidance costs some FID: fid 0.300 (row 1) vs 0.250 (row 2) — holds here
- SupCon helps on unseen styles: not measured (rows 5a/5c missing)
- SupCon helps on seen styles too (the paper: less than on unseen): not measured (rows 1/3 missing)
- stylized R-Precision stays near the backbone's: top-3 0.500 (row 1) vs 0.750 (row 6), ratio 0.67
- stylized FID against the backbone's: 0.300 (row 1) vs 0.200 (row 6), ratio 1.5

## SRA against FID as the style-guidance step size λ sweeps

![sweep](sra_vs_fid.png)

| λ | SRA top-1 % | FID |
|---|---|---|
| lambda = 0 | 50.0 | 0.250 |
| lambda = 1 | 75.0 | 0.300 |
"""


def test_report_md_reads_exactly_so_and_json_holds_the_rows_and_the_context(tmp_path):
    out = tmp_path / "a" / "b"  # folders made as needed
    paths = write_report(out, RESULTS, TABLE_ROWS, sweep_rows([0, 1]), CONTEXT)
    assert (out / "report.md").read_text() == EXPECTED
    assert paths == {"markdown": str(out / "report.md"), "json": str(out / "report.json"),
                     "plot": str(out / "sra_vs_fid.png")}
    doc = json.loads((out / "report.json").read_text())
    assert doc == {"results": RESULTS, "context": CONTEXT}
    # the plot is the sweep's points under its labels, axes FID and SRA top-1 %, with its title, pixel for pixel
    from hyperlora_core.viz.plot import scatter_plot

    scatter_plot([(0.25, 50.0), (0.3, 75.0)], ["lambda = 0", "lambda = 1"], tmp_path / "want.png", xlabel="FID",
                 ylabel="SRA top-1 %", title="style guidance step size sweep")
    assert (out / "sra_vs_fid.png").read_bytes() == (tmp_path / "want.png").read_bytes()


def test_the_header_names_the_sampler_the_rows_ran_with_when_the_context_records_it(tmp_path):
    sampler = {"w_text": 3.0, "w_style": 2.0, "foot_lambda": 1.0, "guidance_space": "motion",
               "guidance_lambda": 3.0, "text_guidance_start": 0.0, "guidance_window": [0.0, 0.5]}
    write_report(tmp_path / "w", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler})
    header = (tmp_path / "w" / "report.md").read_text().splitlines()[2]
    assert header.endswith("on cpu. Sampler: w_text 3, w_style 2; style guidance in motion space, λ 3, steps 0-0.5 "
                           "of the reverse process; foot guidance λ 1; text CFG from 0 of the process.")
    write_report(tmp_path / "e", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, "guidance_window": [0.0, 1.0]})
    assert "λ 3, every step; foot" in (tmp_path / "e" / "report.md").read_text()
    fit = {"reference_fit": {"steps": 300, "lr": 1e-3, "batch": 4}}
    write_report(tmp_path / "f", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, **fit})
    assert (tmp_path / "f" / "report.md").read_text().splitlines()[2].endswith(
        "text CFG from 0 of the process. FiLM factors fitted to each reference at sampling time (300 Adam steps, "
        "lr 0.001, 4 draws a step, under the empty prompt; not the paper's feed-forward f_ψ).")
    fit["reference_fit"]["prompt"] = "caption"
    write_report(tmp_path / "c", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, **fit})
    assert "4 draws a step, under the reference's caption; not" in (tmp_path / "c" / "report.md").read_text()
    fit["reference_fit"].update(prior=0.1, until=0.5)
    write_report(tmp_path / "p", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, **fit})
    assert ("under the reference's caption, pulled towards f_ψ's factors at μ 0.1, read at the first 0.5 of the "
            "reverse steps and f_ψ's tables after; not") in (tmp_path / "p" / "report.md").read_text()
    fit["reference_fit"].update(noisiest=0.5)
    write_report(tmp_path / "n", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, **fit})
    assert "4 draws a step from the noisiest 0.5 of the timesteps, under the reference's caption" in (
        tmp_path / "n" / "report.md").read_text()
    fit["reference_fit"].update(gate=True)
    write_report(tmp_path / "g", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, **fit})
    assert ("not the paper's feed-forward f_ψ), only for references outside the styles f_ψ trained on: those inside "
            "keep f_ψ's factors.") in (tmp_path / "g" / "report.md").read_text()
    write_report(tmp_path / "s", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, "style_cfg": "stylized"})
    assert "Sampler: w_text 3 inside the stylized model (style_cfg stylized); style guidance" in (
        tmp_path / "s" / "report.md").read_text()
    write_report(tmp_path / "s2", RESULTS, TABLE_ROWS, [],
                 {**CONTEXT, **sampler, "style_cfg": "stylized", "w_text_stylized": 2.0})
    assert ("Sampler: w_text 2 inside the stylized model for the style rows (style_cfg stylized), 3 for rows without "
            "a style; style guidance") in (tmp_path / "s2" / "report.md").read_text()
    write_report(tmp_path / "n", RESULTS, TABLE_ROWS, [], {**CONTEXT, **sampler, "reference_fit": {"steps": 0}})
    assert "fitted" not in (tmp_path / "n" / "report.md").read_text()


def test_without_a_sweep_there_is_no_plot_and_no_sweep_section(tmp_path):
    table_only = {k: v for k, v in RESULTS.items() if not k.startswith("sweep-")}
    paths = write_report(tmp_path, table_only, TABLE_ROWS, [], CONTEXT)
    md = (tmp_path / "report.md").read_text()
    assert "plot" not in paths and not (tmp_path / "sra_vs_fid.png").exists()
    assert md == EXPECTED[: EXPECTED.index("## SRA against FID")]
    # the sweep rows never enter the table
    assert "sweep" not in md


def test_each_direction_says_when_it_does_not_hold():
    worse = {**RESULTS, "1": {**RESULTS["1"], "sra_top1": 0.25, "fid": 0.1},
             "3": {"sra_top1": 0.9}, "5c": {"sra_top1": 0.5}}
    assert directions(worse) == [
        "- style-encoder guidance raises SRA: sra_top1 0.250 (row 1) vs 0.500 (row 2) — does NOT hold here",
        "- guidance costs some FID: fid 0.100 (row 1) vs 0.250 (row 2) — does NOT hold here",
        "- SupCon helps on unseen styles: sra_top1 0.125 (row 5a) vs 0.500 (row 5c) — does NOT hold here",
        "- SupCon helps on seen styles too (the paper: less than on unseen): sra_top1 0.250 (row 1) vs 0.900 (row 3) — "
        "does NOT hold here",
        "- stylized R-Precision stays near the backbone's: top-3 0.500 (row 1) vs 0.750 (row 6), ratio 0.67",
        "- stylized FID against the backbone's: 0.100 (row 1) vs 0.200 (row 6), ratio 0.5"]
    assert [line for line in directions({}) if "R-Precision" in line or "stylized FID" in line] == []
    # a backbone FID of 0 (or none) has no ratio to state
    assert not any("stylized FID" in line for line in directions({"1": {"fid": 0.3}, "6": {"fid": 0.0}}))


def test_ties_do_not_hold_a_zero_backbone_gives_nan_and_an_unknown_device_reads_this_machine(tmp_path):
    tie = {"1": {"sra_top1": 0.5, "fid": 0.25, "r_precision_top3": 0.5}, "2": {"sra_top1": 0.5, "fid": 0.25},
           "6": {"r_precision_top3": 0.0}}
    lines = directions(tie)
    assert lines[0] == "- style-encoder guidance raises SRA: sra_top1 0.500 (row 1) vs 0.500 (row 2) — does NOT hold here"
    assert lines[1] == "- guidance costs some FID: fid 0.250 (row 1) vs 0.250 (row 2) — does NOT hold here"
    assert lines[-1] == ("- stylized R-Precision stays near the backbone's: top-3 0.500 (row 1) vs 0.000 (row 6), "
                         "ratio nan")
    ceiling_line = directions({**tie, "6": {"r_precision_top3": 0.75}}, {"ratio": 0.54})[-1]
    assert ceiling_line.endswith("ratio 0.67; real stylized clips score 0.54× real Neutral ones on this evaluator "
                                 "(the ceiling, below)")
    write_report(tmp_path, tie, TABLE_ROWS, [], {"corpus": "c", "prompts": 1, "steps": 2})
    assert "ms/clip = sampling time per clip on this machine." in (tmp_path / "report.md").read_text()


CEILING = {"clips_styled": 608, "clips_neutral": 32, "repeats": 20, "r_precision_top3_neutral": 0.938,
           "mm_dist_neutral": 0.3, "r_precision_top3_styled": 0.506, "mm_dist_styled": 0.872, "ratio": 0.54,
           "per_style": {"March": 0.969, "Aeroplane": 0.219}, "style_aware": {"ratio": 0.89}}


def test_the_r_precision_direction_needs_both_row_1_and_the_backbone():
    only_1 = {"1": {"r_precision_top3": 0.5}}
    only_6 = {"6": {"r_precision_top3": 0.75}}
    for results in (only_1, only_6):
        assert not any("stylized R-Precision" in line for line in directions(results))


def test_the_ceiling_section_gives_row_1s_ratio_only_when_the_backbone_was_scored(tmp_path):
    with_both = {"1": {"r_precision_top3": 0.5}, "6": {"r_precision_top3": 0.75}}
    write_report(tmp_path / "a", with_both, [], [], {}, ceiling=CEILING)
    assert ("A stylizer whose clips were exactly these would score 0.54× the Neutral R-Precision; row 1 scores 0.67× "
            "the backbone's.") in (tmp_path / "a" / "report.md").read_text()
    for results in ({"1": {"r_precision_top3": 0.5}}, {"6": {"r_precision_top3": 0.75}}):
        write_report(tmp_path / "b", results, [], [], {}, ceiling=CEILING)
        assert "would score 0.54× the Neutral R-Precision.\n" in (tmp_path / "b" / "report.md").read_text()


def test_the_style_aware_section_names_its_ceiling(tmp_path):
    results = {"1": {"r_precision_top3": 0.5, "r_precision_top3_style_aware": 0.6, "mm_dist_style_aware": 0.8},
               "6": {"r_precision_top3": 0.75, "r_precision_top3_style_aware": 0.75, "mm_dist_style_aware": 0.5}}
    write_report(tmp_path, results, [], [], {}, ceiling=CEILING)
    assert ("Row 1 / row 6: 0.80×; real styled gestures / real Neutral ones: 0.89× (the ceiling on this evaluator)."
            in (tmp_path / "report.md").read_text())


def test_a_sweep_point_missing_fid_or_sra_is_left_out_of_the_plot_and_its_table(tmp_path):
    # it used to crash the report: the plot's labels counted the points with an SRA, the points needed both
    sweep = sweep_rows([0.0, 1.0, 2.0])
    results = {"sweep-0": {"sra_top1": 0.5, "fid": 0.25}, "sweep-1": {"sra_top1": 0.75}, "sweep-2": {"fid": 0.4}}
    paths = write_report(tmp_path, results, [], sweep, {})
    text = (tmp_path / "report.md").read_text()
    assert "plot" in paths and "| lambda = 0 | 50.0 | 0.250 |" in text
    assert "lambda = 1 |" not in text and "lambda = 2 |" not in text


def test_a_sweep_row_without_results_is_left_out_rather_than_failing_the_report(tmp_path):
    sweep = sweep_rows([0.0, 1.0])
    paths = write_report(tmp_path, {"sweep-1": {"sra_top1": 0.75, "fid": 0.3}}, [], sweep, {})
    text = (tmp_path / "report.md").read_text()
    assert "plot" in paths and "| lambda = 1 | 75.0 | 0.300 |" in text and "lambda = 0 |" not in text
    assert write_report(tmp_path / "none", {}, [], sweep, {}) == {
        "markdown": str(tmp_path / "none" / "report.md"), "json": str(tmp_path / "none" / "report.json")}


def test_the_fid_ceiling_gives_row_1s_fid_ratio_only_when_both_rows_have_an_fid(tmp_path):
    ceiling = {**CEILING, "fid_reference": 187, "fid_generated": 256, "fid_repeats": 10, "fid_neutral": 0.02,
               "fid_neutral_sd": 0.005, "fid_styled": 0.19, "fid_styled_sd": 0.014, "fid_ratio": 9.5}
    write_report(tmp_path / "a", {"1": {"fid": 0.3}, "6": {"fid": 0.1}}, [], [], {}, ceiling=ceiling)
    assert "would score 9.5× the backbone's FID; row 1 scores 3.0×.\n" in (tmp_path / "a" / "report.md").read_text()
    for results in ({"1": {"fid": 0.3}}, {"6": {"fid": 0.1}}, {"1": {"fid": 0.3}, "6": {"fid": 0.0}}):
        write_report(tmp_path / "b", results, [], [], {}, ceiling=ceiling)
        assert "would score 9.5× the backbone's FID.\n" in (tmp_path / "b" / "report.md").read_text()


def test_the_header_names_the_judges_that_scored_the_rows(tmp_path):
    judges = {"classifier": {"source": "shipped", "steps": 300, "sha256": "ab" * 32},
              "evaluator": {"source": "trained", "steps": 2000, "sha256": "cd" * 32},
              "evaluator_style_aware": {"source": "trained", "steps": 500, "sha256": "ef" * 32}}
    write_report(tmp_path / "j", RESULTS, TABLE_ROWS, [], {**CONTEXT, "judges": judges})
    header = (tmp_path / "j" / "report.md").read_text().splitlines()[2]
    assert header.endswith("sampling time per clip on cpu. Judges: classifier shipped (300 steps, weights sha256 "
                           "abababababab), evaluator trained here (2000 steps, weights sha256 cdcdcdcdcdcd), style-aware "
                           "evaluator trained here (500 steps, weights sha256 efefefefefef).")


def test_a_sweep_row_gets_its_own_per_style_table_beside_the_table_rows(tmp_path):
    by = {"Zombie": {"n": 4, "top1": 0.5, "top5": 1.0, "most_picked": "Zombie", "most_picked_share": 0.5}}
    results = {**RESULTS, "1": {**RESULTS["1"], "sra_by_style": by}, "sweep-1": {**RESULTS["sweep-1"], "sra_by_style": by}}
    write_report(tmp_path / "b", results, TABLE_ROWS, sweep_rows([0, 1]), CONTEXT)
    md = (tmp_path / "b" / "report.md").read_text()
    section = md[md.index("## SRA by reference style"):]
    assert section.index("Row 1:") < section.index("Row sweep-1:")
    assert "| Zombie | 4 | 50.0 | 100.0 | Zombie (50 %) |" in section[section.index("Row sweep-1:"):]


def test_rows_split_by_content_get_a_section_with_one_line_each(tmp_path):
    split = {"locomotion": {"n": 3, "top1": 1.0, "top5": 1.0}, "in place": {"n": 1, "top1": 0.0, "top5": 0.0},
             "unmatched": {"n": 0}}
    results = {**RESULTS, "1": {**RESULTS["1"], "sra_by_content": split}}
    write_report(tmp_path / "c", results, TABLE_ROWS, [], CONTEXT)
    md = (tmp_path / "c" / "report.md").read_text()
    section = md[md.index("## SRA by what the prompt asks for"):]
    assert "| 1 | 3 | 100.0 | 100.0 | 1 | 0.0 | 0.0 | 0 |" in section and "| 2 |" not in section
    write_report(tmp_path / "n", RESULTS, TABLE_ROWS, [], CONTEXT)
    assert "## SRA by what the prompt asks for" not in (tmp_path / "n" / "report.md").read_text()
