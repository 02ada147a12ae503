"""``python jobs/eval.py`` end to end at a tiny size: metric models trained, rows sampled through the Ray pipeline,
report written."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hyperlora_core.data.corpus.styles import VALIDATION_STYLES
from hyperlora_core.shards.read import read_output

REPO = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.ray, pytest.mark.slow]


def test_eval_job_writes_a_report_with_the_rows_it_ran(tmp_path, tiny_corpus):
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", HF_HUB_OFFLINE="1")
    env.pop("RAY_ADDRESS", None)
    cmd = [sys.executable, str(REPO / "jobs" / "eval.py"), "--out", str(tmp_path / "ev"), "--corpus", str(tiny_corpus),
           "--small-models", "--classifier-steps", "30", "--evaluator-steps", "30", "--prompts", "4", "--steps", "2",
           "--rows", "1,3,5v,7,ceiling", "--sweep", "", "--style-aware-evaluator",
           "--weights-validation", str(REPO / "hyperlora_core" / "weights" / "embedded")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    doc = json.loads((tmp_path / "ev" / "report.json").read_text())
    report = doc["results"]
    assert set(report) == {"1", "3", "5v", "7"} and report["3"] == {"skipped": "no --weights-nosupcon bundle"}
    # row 5v: the validation bundle, references of the validation styles only
    validation = read_output(str(tmp_path / "ev" / "rows" / "5v"))
    assert set(validation.style_labels) <= set(VALIDATION_STYLES) and len(validation.clip_id) == 4
    assert report["5v"]["sra_n"] == 4 and doc["context"]["weights_validation"].endswith("embedded")
    row = report["1"]
    for key in ("sra_top1", "r_precision_top3", "mm_dist", "fid", "fsr", "ms_per_clip"):
        assert row[key] is not None, key
    # the row's numbers are its own shards': every clip scored, FSR the mean of their per-clip column
    arrays = read_output(str(tmp_path / "ev" / "rows" / "1"))
    assert row["clips"] == len(arrays.clip_id) == 4 and row["sra_n"] == 4  # every clip has a seen style
    assert row["fsr"] == pytest.approx(float(np.mean(arrays.metrics["foot_skating_ratio"])), abs=1e-6)
    assert all(round(row[k] * 4, 6) == int(round(row[k] * 4)) for k in ("sra_top1", "sra_top3", "sra_top5"))
    assert row["sra_top1"] <= row["sra_top3"] <= row["sra_top5"] and row["fid"] >= 0.0 and row["ms_per_clip"] > 0
    # ground truth: real clips do not skate, and their SRA is the classifier's own held-out accuracy
    real = report["7"]
    assert real["fsr"] == 0.0 and real["clips"] >= 1
    classifier = json.loads((tmp_path / "ev" / "report.json").read_text())["context"]["classifier"]
    assert real["sra_top1"] == classifier["heldout_top1"]
    md = (tmp_path / "ev" / "report.md").read_text()
    assert "| 1 | HyperLoRA (full) |" in md and "real clips (ground truth)" in md
    # the judges on real styled gestures, written under the output folder and scored by the same judges
    ceiling = doc["ceiling"]
    assert ceiling["clips_neutral"] == 32 and ceiling["clips_styled"] == 32 * 19
    assert (tmp_path / "ev" / "style_contents" / "style_contents.json").is_file()
    assert "## The judges on real stylized clips (the ceiling)" in md
    # its FID is sized as the rows' is: the test set's clip count as the reference, a row's clip count a draw
    from hyperlora_core.eval.assets import real_test_clips

    test_clips = len(real_test_clips(tiny_corpus / "humanml3d")[0])
    assert ceiling["fid_generated"] == 4 and ceiling["fid_reference"] == test_clips
    marker = json.loads((tmp_path / "ev" / "style_contents_fid" / "style_contents.json").read_text())
    assert marker["per_style"] == 4 + test_clips and ceiling["fid_neutral"] > 0 and ceiling["fid_ratio"] > 0
    assert f"FID against {test_clips} other Neutral clips of the same actions" in md
    # the style-aware evaluator scores the same clips beside the table's evaluator, and the ceiling too
    assert 0.0 <= row["r_precision_top3_style_aware"] <= 1.0 and row["mm_dist_style_aware"] > 0
    assert "r_precision_top3_style_aware" in real and 0.0 < ceiling["style_aware"]["ratio"]
    assert doc["context"]["evaluator_style_aware"]["extra_train_pairs"] == 32 * 20
    assert "## R-Precision from the style-aware evaluator" in md
    # the header names the three judges that scored the rows, each trained here at the steps asked
    judges = doc["context"]["judges"]
    assert {k: (v["source"], v["steps"]) for k, v in judges.items()} == {
        "classifier": ("trained", 30), "evaluator": ("trained", 30), "evaluator_style_aware": ("trained", 30)}
    assert "Judges: classifier trained here (30 steps" in md and "style-aware evaluator trained here (30 steps" in md
