"""The style-aware evaluator: trained on the content clips plus the seen styles' gesture clips under their own
captions, loaded back when it is there, and reported beside the table's evaluator."""
from __future__ import annotations

import pytest

from hyperlora_core.data.corpus.style_contents import write_style_contents
from hyperlora_core.errors import InputError
from hyperlora_core.eval.evaluator_train import read_pairs, train_evaluator
from hyperlora_core.eval.report import style_aware_lines, write_report
from hyperlora_core.eval.protocol import TABLE_ROWS
from hyperlora_core.eval.style_aware import NAME, TRAIN_SEED, captioned_pairs, style_aware_scorer
from hyperlora_core.judges.evaluator import EvaluatorConfig


@pytest.fixture(scope="module")
def gestures(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sa") / "style_contents"
    write_style_contents(folder, per_style=2, seed=TRAIN_SEED)
    return folder


def test_the_gesture_clips_become_pairs_with_every_caption(gestures, tmp_path):
    import shutil

    pairs = captioned_pairs(gestures)
    assert len(pairs) == 2 * 20 and len(set(pairs.names)) == len(pairs)
    first = sorted((gestures / "texts").iterdir())[0]
    assert pairs.captions[0] == [line.split("#")[0] for line in first.read_text().splitlines() if line.strip()]
    assert all(m.shape[1] == 263 and len(m) <= 196 for m in pairs.motions)
    copy = tmp_path / "copy"
    shutil.copytree(gestures, copy)
    (copy / "texts" / first.name).unlink()
    with pytest.raises(InputError, match="a style-contents clip without a caption"):
        captioned_pairs(copy)


def test_extra_pairs_join_the_training_split_and_are_counted(tiny_corpus, gestures, tmp_path):
    root = tiny_corpus / "humanml3d"
    extra = captioned_pairs(gestures)
    base = len(read_pairs(root, "train"))
    cfg = EvaluatorConfig(width=32, embed_dim=32, dropout=0.0)
    _, report = train_evaluator(root, cfg, steps=2, seed=0, log=lambda _: None)
    _, with_extra = train_evaluator(root, cfg, steps=2, seed=0, log=lambda _: None, extra_train=extra)
    assert report["train_pairs"] == base and "extra_train_pairs" not in report
    assert with_extra["train_pairs"] == base + len(extra) and with_extra["extra_train_pairs"] == len(extra)


def test_the_scorer_is_trained_once_under_models_and_then_loaded(tiny_corpus, tmp_path):
    lines = []
    scorer, report = style_aware_scorer(tiny_corpus / "humanml3d", tmp_path, steps=3, small=True, log=lines.append)
    run = tmp_path / NAME
    assert (run / "evaluator.json").is_file() and (run / "style_contents" / "style_contents.json").is_file()
    assert report["style_contents"] == {"per_style": 32, "seed": TRAIN_SEED, "clips": 32 * 20}
    assert report["extra_train_pairs"] == 32 * 20 and any("style-aware" in line for line in lines)
    again, report2 = style_aware_scorer(tiny_corpus / "humanml3d", tmp_path, steps=3, small=True,
                                        log=lambda _: pytest.fail("loaded, not trained"))
    assert report2 == report
    assert (again.text_embeddings(["a person waves"]) == scorer.text_embeddings(["a person waves"])).all()


def test_the_report_shows_the_style_aware_r_precision_beside_the_table_s(tmp_path):
    results = {"1": {"r_precision_top3": 0.45, "r_precision_top3_style_aware": 0.438, "mm_dist_style_aware": 0.965},
               "6": {"r_precision_top3": 0.75, "r_precision_top3_style_aware": 0.609, "mm_dist_style_aware": 0.512}}
    ceiling = {"style_aware": {"ratio": 0.864}}
    assert style_aware_lines(results, ceiling) == [
        "## R-Precision from the style-aware evaluator", "",
        "The text–motion evaluator trained also on the seen styles performing gestures (`eval/style_aware.py`), beside "
        "the evaluator of the table above.", "",
        "| row | R-Prec top-3, style-aware | MM Dist, style-aware | R-Prec top-3, the table's |", "|---|---|---|---|",
        "| 1 | 0.438 | 0.965 | 0.450 |", "| 6 | 0.609 | 0.512 | 0.750 |", "",
        "Row 1 / row 6: 0.72×; real styled gestures / real Neutral ones: 0.86× (the ceiling on this evaluator).", ""]
    assert style_aware_lines({"1": {"r_precision_top3": 0.45}}, None) == []
    assert style_aware_lines(results, None)[-2] == "Row 1 / row 6: 0.72×."  # no ceiling run: the ratio alone
    assert style_aware_lines({k: v for k, v in results.items() if k == "1"}, ceiling)[-2] == \
        "Real styled gestures / real Neutral ones: 0.86× (the ceiling on this evaluator)."
    write_report(tmp_path, results, TABLE_ROWS, [], {"corpus": "c", "prompts": 4, "steps": 2})
    assert "## R-Precision from the style-aware evaluator" in (tmp_path / "report.md").read_text()


def test_the_full_size_evaluator_is_the_default(tiny_corpus, tmp_path):
    import json

    style_aware_scorer(tiny_corpus / "humanml3d", tmp_path, steps=1, log=lambda _: None)
    saved = json.loads((tmp_path / NAME / "evaluator.json").read_text())
    assert saved["config"]["width"] == EvaluatorConfig().width != EvaluatorConfig(width=64).width
