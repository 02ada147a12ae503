"""The evaluation protocol: rows become augment jobs with the right settings; the report states the directions."""
from __future__ import annotations

from hyperlora_core.data.corpus.styles import UNSEEN_STYLES, VALIDATION_STYLES
from hyperlora_core.eval.protocol import (TABLE_ROWS, VALIDATION_ROWS, EvalSettings, format_table, row_config, row_weights,
                                         sweep_rows)
from hyperlora_core.pipeline.job import style_labels
from hyperlora_core.eval.report import directions, write_report


def test_each_row_is_an_augment_job_with_the_rows_settings():
    s = EvalSettings(out="/tmp/e", corpus="/tmp/c", weights_nosupcon="/tmp/nosup", prompts=8, steps=5)
    rows = {r.key: r for r in TABLE_ROWS}
    full, no_guid, no_sup, unseen, text = (row_config(s, rows[k]) for k in ("1", "2", "3", "5a", "6"))
    assert full.pairing == "random" and full.prompt_split == "test" and full.variants == 1 and full.prompts == 8
    assert full.style_labels == "seen" and unseen.style_labels == "unseen"
    assert full.sampler_config().style_guidance and not no_guid.sampler_config().style_guidance
    assert full.sampler_config().steps == 5 and full.out == "/tmp/e/rows/1" and full.cache == "/tmp/e/cache"
    assert no_sup.weights == "/tmp/nosup" and full.weights == "embedded"
    assert text.style_source == "none" and text.style_labels is None
    assert full.scorers == "none"  # sampling time per clip is sampling only; the eval's judges score afterwards
    sweep = sweep_rows([0.0, 1.5])
    assert [r.guidance for r in sweep] == [False, True] and row_config(s, sweep[1]).sampler.guidance_lambda == 1.5
    assert row_weights(EvalSettings(), rows["3"]) is None  # no ablation bundle: the row is skipped


def test_the_validation_row_reads_the_held_out_seen_styles_with_the_validation_bundle():
    (row,) = VALIDATION_ROWS
    assert row.key == "5v" and row.guidance and row.key not in {r.key for r in TABLE_ROWS}
    assert row_weights(EvalSettings(weights_nosupcon="/tmp/nosup"), row) is None  # no validation bundle: skipped
    cfg = row_config(EvalSettings(out="/tmp/e", weights_validation="/tmp/val"), row)
    assert cfg.weights == "/tmp/val" and cfg.out == "/tmp/e/rows/5v"
    assert style_labels(cfg) == list(VALIDATION_STYLES)  # the augment job's reading of the row's style set
    assert not set(VALIDATION_STYLES) & set(UNSEEN_STYLES) and len(VALIDATION_STYLES) == 5


def test_the_report_checks_the_papers_directions_with_numbers(tmp_path):
    results = {"1": {"sra_top1": 0.6, "fid": 2.0, "r_precision_top3": 0.5},
               "2": {"sra_top1": 0.4, "fid": 1.0},
               "6": {"r_precision_top3": 0.6},
               "3": {"skipped": "no --weights-nosupcon bundle"},
               "sweep-0": {"sra_top1": 0.4, "fid": 1.0}, "sweep-1": {"sra_top1": 0.6, "fid": 2.0}}
    lines = directions(results)
    assert any("raises SRA" in ln and "holds" in ln and "0.600" in ln for ln in lines)
    assert any("unseen" in ln and "not measured" in ln for ln in lines)
    table = format_table(results, TABLE_ROWS)
    assert "| 1 | HyperLoRA (full) | 60.0 |" in table and "skipped" in table
    paths = write_report(tmp_path, results, TABLE_ROWS, sweep_rows([0, 1]), {"corpus": "c", "prompts": 4, "steps": 2})
    assert (tmp_path / "sra_vs_fid.png").stat().st_size > 0 and "plot" in paths
    assert "does NOT hold" not in (tmp_path / "report.md").read_text().split("raises SRA")[1].split("\n")[0]


def test_the_table_reports_sra_top5_with_its_95_percent_interval():
    table = format_table({"1": {"sra_top1": 0.5, "sra_top5": 0.75, "sra_n": 64}, "6": {"r_precision_top3": 0.6}},
                         TABLE_ROWS)
    assert "SRA top-5 % (95% CI)" in table
    assert "| 75.0 ± 10.6 |" in table  # 1.96 * sqrt(0.75 * 0.25 / 64) = 0.106
    assert table.splitlines()[0].count("|") == table.splitlines()[2].count("|")


def test_sra_by_style_says_per_reference_style_how_often_it_is_recognised_and_what_it_becomes_instead():
    import numpy as np
    from hyperlora_core.eval.protocol import format_by_style, sra_by_style

    classes = ["Neutral", "Crouched", "Robot", "Zombie", "Stiff", "Proud", "March"]
    # Robot's two clips: one ranked first, one ranked second behind Stiff; Zombie's three: all ranked first as Stiff,
    # Zombie last of all in one of them.
    probs = np.array([[0, 0, .9, 0, .1, 0, 0], [0, 0, .3, 0, .7, 0, 0],
                      [0, .1, 0, .2, .7, 0, 0], [0, .1, 0, .2, .7, 0, 0], [.2, .2, .1, 0, .3, .1, .1]])
    labels = np.array([2, 2, 3, 3, 3])
    by = sra_by_style(probs, labels, classes)
    assert list(by) == ["Robot", "Zombie"]
    assert by["Robot"] == {"n": 2, "top1": 0.5, "top5": 1.0, "most_picked": "Robot", "most_picked_share": 0.5}
    assert by["Zombie"]["top1"] == 0.0 and by["Zombie"]["top5"] == 2 / 3
    assert by["Zombie"]["most_picked"] == "Stiff" and by["Zombie"]["most_picked_share"] == 1.0
    md = format_by_style({"5v": {"sra_by_style": by}, "6": {"r_precision_top3": 0.5}})
    assert md.startswith("Row 5v:") and "| Zombie | 3 | 0.0 | 66.7 | Stiff (100 %) |" in md and "Row 6" not in md


def test_sra_by_content_splits_a_row_into_locomotion_and_in_place_prompts_and_says_what_matched_neither():
    import numpy as np
    from hyperlora_core.eval.protocol import format_by_content, sra_by_content

    # clip 0 walks (ranked first), clip 1 walks (its style ranked 6th), clip 2 waves (ranked second), clip 3 is a
    # prompt from elsewhere and counts in neither half
    probs = np.array([[.9, .1, 0, 0, 0, 0, 0], [.3, .2, .15, .14, .12, .09, 0],
                      [.3, .6, .1, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0, 0]])
    labels = np.array([0, 6, 0, 0])
    prompts = ["a person walks forward.", "someone is walking backwards", "a man waves with his right hand",
               "a person does a cartwheel"]
    by = sra_by_content(probs, labels, prompts)
    assert by == {"locomotion": {"n": 2, "top1": 0.5, "top5": 0.5}, "in place": {"n": 1, "top1": 0.0, "top5": 1.0},
                  "unmatched": {"n": 1}}
    md = format_by_content({"1": {"sra_by_content": by}, "6": {"r_precision_top3": 0.5}})
    assert md.splitlines()[2] == "| 1 | 2 | 50.0 | 50.0 | 1 | 0.0 | 100.0 | 1 |" and len(md.splitlines()) == 3
    assert sra_by_content(probs, labels, ["a person does a cartwheel"] * 4) == {}  # real HumanML3D prompts: no split
    assert format_by_content({"6": {"r_precision_top3": 0.5}}) == ""
