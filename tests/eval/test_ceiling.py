"""The judges on real stylized clips: the R-Precision and SRA that motion which is exactly right gets."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hyperlora_core.data.corpus.style_contents import write_style_contents
from hyperlora_core.data.corpus.styles import STYLE_NAMES, UNSEEN_STYLES
from hyperlora_core.errors import InputError
from hyperlora_core.eval.ceiling import NEUTRAL, judge_ceiling, styled_clips
from hyperlora_core.eval.protocol import TABLE_ROWS
from hyperlora_core.eval.report import directions, write_report
from hyperlora_core.judges.classifier import load_classifier
from hyperlora_core.judges.evaluator import MotionTextScorer
from hyperlora_core.judges.scorer import SHIPPED_SCORERS

SEEN = sorted(set(STYLE_NAMES) - set(UNSEEN_STYLES))


@pytest.fixture(scope="module")
def gestures(tmp_path_factory):
    """32 real clips per seen style on gesture content (one R-Precision batch a style), written once."""
    folder = tmp_path_factory.mktemp("ceiling") / "style_contents"
    write_style_contents(folder, per_style=32)
    return folder


class LookupScorer:
    """A text–motion scorer whose retrieval is known in advance (a stand-in for the evaluator's interface, so the
    grouping arithmetic can be checked exactly): each caption has its own random embedding; a Neutral clip's
    motion embedding is its caption's, a styled clip's is random. Neutral retrieval is then perfect, styled at
    chance (3/32 at top-3)."""

    def __init__(self, folder):
        feats, texts, styles = styled_clips(folder)
        rng = np.random.default_rng(1)
        self.text_vec = {t: rng.normal(size=16) for t in sorted(set(texts))}
        self.motion_vec = {f[:196].tobytes(): (self.text_vec[t] if s == NEUTRAL else rng.normal(size=16))
                           for f, t, s in zip(feats, texts, styles)}

    def text_embeddings(self, texts):
        return np.stack([self.text_vec[t] for t in texts])

    def motion_embeddings(self, feats):
        return np.stack([self.motion_vec[f.tobytes()] for f in feats])


class OracleClassifier:
    """Knows each clip's style from a table; ranks it first for the styles listed as recognised, last otherwise."""

    def __init__(self, folder, recognised):
        feats, _, styles = styled_clips(folder)
        self.classes = list(STYLE_NAMES)
        self.style_of = {f[:196].tobytes(): s for f, s in zip(feats, styles)}
        self.recognised = set(recognised)

    def predict(self, feats):
        probs = np.full((len(feats), len(self.classes)), 1.0)
        for i, f in enumerate(feats):
            k = self.classes.index(self.style_of[f.tobytes()])
            probs[i, k] = 10.0 if self.style_of[f.tobytes()] in self.recognised else 0.0
        return probs / probs.sum(1, keepdims=True)


def test_styled_clips_reads_every_seen_style_with_its_own_caption(gestures):
    feats, texts, styles = styled_clips(gestures)
    assert sorted(set(styles)) == SEEN and len(feats) == 32 * len(SEEN)
    assert all(styles.count(s) == 32 for s in SEEN)
    first = sorted((gestures / "new_joint_vecs").iterdir())[0].stem
    assert texts[0] == (gestures / "texts" / f"{first}.txt").read_text().splitlines()[0].split("#")[0]
    assert all(f.ndim == 2 and f.shape[1] == 263 for f in feats) and all(t for t in texts)


def test_a_clip_without_its_caption_is_refused_naming_the_file(gestures, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(gestures, copy)
    victim = sorted((copy / "texts").iterdir())[3]
    victim.unlink()
    with pytest.raises(InputError) as err:
        styled_clips(copy)
    assert str(victim) in str(err.value) and "without a caption" in str(err.value) and "no file" in str(err.value)


def test_the_ceiling_scores_styled_clips_against_neutral_clips_of_the_same_actions(gestures):
    recognised = SEEN[:5]
    c = judge_ceiling(LookupScorer(gestures), OracleClassifier(gestures, recognised), gestures, repeats=3,
                      log=lambda _: None)
    assert c["clips_neutral"] == 32 and c["clips_styled"] == 32 * (len(SEEN) - 1) and c["repeats"] == 3
    assert c["r_precision_top3_neutral"] > 0.9  # ties between repeated captions only
    assert c["r_precision_top3_styled"] < 0.25  # chance is 3/32
    assert c["ratio"] == pytest.approx(c["r_precision_top3_styled"] / c["r_precision_top3_neutral"])
    assert sorted(c["per_style"]) == SEEN and c["per_style"][NEUTRAL] == c["r_precision_top3_neutral"]
    assert max(v for s, v in c["per_style"].items() if s != NEUTRAL) < 0.4
    assert c["mm_dist_neutral"] == pytest.approx(0.0, abs=1e-12) and c["mm_dist_styled"] > 1.0
    # SRA counts the styled clips only: 4 of the 5 recognised styles are not Neutral
    assert c["sra_n"] == 32 * (len(SEEN) - 1)
    assert c["sra_top1"] == pytest.approx(32 * len(set(recognised) - {NEUTRAL}) / c["sra_n"])


def test_the_shipped_judges_give_real_styled_gestures_less_r_precision_than_neutral_ones(gestures):
    scorer, clf = MotionTextScorer.load(SHIPPED_SCORERS), load_classifier(SHIPPED_SCORERS)
    c = judge_ceiling(scorer, clf, gestures, repeats=2, log=lambda _: None)
    # measured on the shipped evaluator (docs/fidelity.md, "The judges' ceiling"): 0.938 Neutral, 0.506 styled
    assert c["r_precision_top3_neutral"] > 0.8 and c["ratio"] < 0.8
    assert 0.0 < c["sra_top5"] <= 1.0 and c["sra_n"] == 32 * (len(SEEN) - 1)


def test_fewer_than_one_batch_a_style_is_refused(tmp_path):
    with pytest.raises(ValueError, match="per_style: expected at least 32"):
        judge_ceiling(None, None, tmp_path / "x", per_style=31)
    assert not (tmp_path / "x").exists()


def test_the_report_puts_the_ceiling_beside_the_stylized_ratio(tmp_path):
    results = {"1": {"sra_top1": 0.6, "r_precision_top3": 0.45}, "6": {"r_precision_top3": 0.75}}
    ceiling = {"clips_styled": 608, "clips_neutral": 32, "repeats": 20, "r_precision_top3_neutral": 0.938,
               "r_precision_top3_styled": 0.506, "ratio": 0.54, "mm_dist_neutral": 0.3, "mm_dist_styled": 0.87,
               "per_style": {"Neutral": 0.938, "Crouched": 0.406}, "sra_top1": 0.673, "sra_top5": 0.847, "sra_n": 608}
    assert any("ratio 0.60; real stylized clips score 0.54×" in ln for ln in directions(results, ceiling))
    write_report(tmp_path, results, TABLE_ROWS, [], {"corpus": "c", "prompts": 4, "steps": 2}, ceiling=ceiling)
    md = (tmp_path / "report.md").read_text()
    assert md.startswith("# Evaluation report") and "## The paper's directions, measured" in md  # added, not replaced
    assert "ratio 0.60; real stylized clips score 0.54× real Neutral ones on this evaluator (the ceiling, below)" in md
    assert "## The judges on real stylized clips (the ceiling)" in md
    assert "| styled | 0.506 | 0.870 |" in md and "would score 0.54× the Neutral R-Precision; row 1 scores 0.60×" in md
    assert md.index("| Neutral | 0.938 |") < md.index("| Crouched | 0.406 |")
    assert "SRA top-1 67.3 %, top-5 84.7 % of 608 clips" in md
    assert json.loads((tmp_path / "report.json").read_text())["ceiling"]["ratio"] == 0.54
    write_report(tmp_path, results, TABLE_ROWS, [], {"corpus": "c", "prompts": 4, "steps": 2})
    assert "ceiling" not in (tmp_path / "report.md").read_text()
    assert "ceiling" not in json.loads((tmp_path / "report.json").read_text())


def test_the_report_section_reads_exactly_so():
    from hyperlora_core.eval.ceiling import ceiling_lines

    c = {"clips_styled": 608, "clips_neutral": 32, "repeats": 20, "r_precision_top3_neutral": 0.9375,
         "r_precision_top3_styled": 0.50625, "ratio": 0.54, "mm_dist_neutral": 0.3, "mm_dist_styled": 0.8721,
         "per_style": {"Crouched": 0.40625, "Neutral": 0.9375, "March": 0.96875}, "sra_top1": 0.673, "sra_top5": 0.847,
         "sra_n": 608}
    assert ceiling_lines(c, 0.6) == [
        "## The judges on real stylized clips (the ceiling)", "",
        "608 real clips of the seen styles on gesture content and 32 Neutral clips of the same actions "
        "(`data/corpus/style_contents.py`), each captioned; R-Precision top-3 averaged over 20 random batchings of 32.",
        "",
        "| clips | R-Prec top-3 | MM Dist |", "|---|---|---|",
        "| Neutral | 0.938 | 0.300 |",
        "| styled | 0.506 | 0.872 |", "",
        "A stylizer whose clips were exactly these would score 0.54× the Neutral R-Precision; row 1 scores 0.60× the "
        "backbone's.",
        "The classifier, trained on locomotion, recognises these styles on gestures: SRA top-1 67.3 %, top-5 84.7 % "
        "of 608 clips.",
        "", "| style | R-Prec top-3 |", "|---|---|",
        "| March | 0.969 |", "| Neutral | 0.938 |", "| Crouched | 0.406 |", ""]
    no_ratio = ceiling_lines({k: v for k, v in c.items() if not k.startswith("sra")}, None)
    assert "A stylizer whose clips were exactly these would score 0.54× the Neutral R-Precision." in no_ratio
    assert not any("classifier" in line for line in no_ratio)


def test_the_batchings_are_seeded_and_twenty_by_default(gestures):
    scorer = LookupScorer(gestures)
    a = judge_ceiling(scorer, OracleClassifier(gestures, []), gestures, log=lambda _: None)
    b = judge_ceiling(scorer, OracleClassifier(gestures, []), gestures, log=lambda _: None)
    assert a["repeats"] == 20 and a == b
    from hyperlora_core.eval.ceiling import retrieval_hits

    feats, texts, styles = styled_clips(gestures)
    t, m = scorer.text_embeddings(texts), scorer.motion_embeddings([f[:196] for f in feats])
    assert retrieval_hits(t, m, 5, 0) == retrieval_hits(t, m, 5, 0) != retrieval_hits(t, m, 5, 1)


def test_a_folder_without_neutral_clips_is_refused_naming_it_and_the_styles_it_has(gestures, tmp_path):
    copy = tmp_path / "no_neutral"
    shutil.copytree(gestures, copy)
    names = copy / "100STYLE_name_dict_Filter.txt"
    neutral = [line.split()[0] for line in names.read_text().splitlines() if " Neutral_" in line]
    names.write_text("".join(line + "\n" for line in names.read_text().splitlines() if " Neutral_" not in line))
    index = json.loads((copy / "100style_smoodi.json").read_text())
    del index[NEUTRAL]
    (copy / "100style_smoodi.json").write_text(json.dumps(index))
    for cid in neutral:
        (copy / "new_joint_vecs" / f"{cid}.npy").unlink()
        (copy / "texts" / f"{cid}.txt").unlink()
    with pytest.raises(InputError) as err:
        judge_ceiling(LookupScorer(gestures), OracleClassifier(gestures, []), copy, repeats=1, log=lambda _: None)
    assert str(err.value) == (f"{copy}: no Neutral clips to compare the styled ones with; field styles; "
                              f"expected Neutral; found {', '.join(s for s in SEEN if s != NEUTRAL)}")


def test_the_default_seed_is_0(gestures):
    scorer, clf = LookupScorer(gestures), OracleClassifier(gestures, [])
    assert judge_ceiling(scorer, clf, gestures, repeats=3, log=lambda _: None) == \
        judge_ceiling(scorer, clf, gestures, repeats=3, seed=0, log=lambda _: None) != \
        judge_ceiling(scorer, clf, gestures, repeats=3, seed=5, log=lambda _: None)


class ShiftScorer:
    """Motion embeddings drawn per clip from N(0, I) in 4 dimensions, styled clips shifted by ``shift`` along the
    first axis; records every clip it was asked to embed."""

    def __init__(self, folder, shift):
        feats, _, styles = styled_clips(folder)
        rng = np.random.default_rng(3)
        self.vec = {f[:196].tobytes(): rng.normal(size=4) + (0.0 if s == NEUTRAL else shift) * np.eye(4)[0]
                    for f, s in zip(feats, styles)}
        self.asked: list[bytes] = []

    def motion_embeddings(self, feats):
        self.asked += [f.tobytes() for f in feats]
        return np.stack([self.vec[f.tobytes()] for f in feats])


@pytest.fixture(scope="module")
def fid_gestures(tmp_path_factory):
    """The folder for a 40-clip reference and 30-clip draws: 70 clips a seen style."""
    folder = tmp_path_factory.mktemp("fid_ceiling") / "style_contents"
    write_style_contents(folder, per_style=70)
    return folder


def test_the_fid_ceiling_writes_reference_and_draw_clips_of_every_seen_style(fid_gestures, tmp_path):
    from hyperlora_core.eval.ceiling import fid_ceiling

    # fid_gestures' folder is taken as it is (another per_style would be refused: "holds style contents of other
    # arguments"), and a missing one is written with the same arguments.
    shutil.copytree(fid_gestures, tmp_path / "copy")
    fid_ceiling(ShiftScorer(fid_gestures, 1.0), tmp_path / "copy", 40, 30, repeats=1, log=lambda _: None)
    with pytest.raises(InputError, match="holds style contents of other arguments"):
        fid_ceiling(ShiftScorer(fid_gestures, 1.0), tmp_path / "copy", 40, 31, repeats=1, log=lambda _: None)


def test_a_judge_blind_to_style_puts_the_fid_ceiling_near_1_and_a_style_shift_adds_its_square(fid_gestures):
    from hyperlora_core.eval.ceiling import fid_ceiling

    blind = fid_ceiling(ShiftScorer(fid_gestures, 0.0), fid_gestures, 40, 30, repeats=8, log=lambda _: None)
    assert {k: blind[k] for k in ("fid_reference", "fid_generated", "fid_repeats")} == \
        {"fid_reference": 40, "fid_generated": 30, "fid_repeats": 8}
    assert 0.0 < blind["fid_neutral"] < 1.0 and 0.5 < blind["fid_ratio"] < 2.0
    assert blind["fid_ratio"] == blind["fid_styled"] / blind["fid_neutral"]
    shifted = fid_ceiling(ShiftScorer(fid_gestures, 3.0), fid_gestures, 40, 30, repeats=8, log=lambda _: None)
    # the same draws (same seed): only the styled side moves, by about the squared mean shift of 9
    assert shifted["fid_neutral"] == blind["fid_neutral"] and shifted["fid_neutral_sd"] == blind["fid_neutral_sd"]
    assert shifted["fid_styled"] - blind["fid_styled"] == pytest.approx(9.0, rel=0.2)
    assert shifted["fid_ratio"] > 10 and shifted["fid_styled_sd"] > 0


def test_each_draw_scores_other_neutral_clips_than_its_reference_and_embeds_each_clip_once(fid_gestures):
    from hyperlora_core.eval.ceiling import fid_ceiling

    scorer = ShiftScorer(fid_gestures, 3.0)
    lines: list[str] = []
    one = fid_ceiling(scorer, fid_gestures, 40, 30, repeats=1, seed=2, log=lines.append)
    feats, _, styles = styled_clips(fid_gestures)
    neutral = {f[:196].tobytes() for f, s in zip(feats, styles) if s == NEUTRAL}
    asked = scorer.asked
    assert len(asked) == len(set(asked)) == 100  # 70 Neutral (40 + 30) and 30 styled
    assert len(neutral & set(asked)) == 70
    # Scoring the reference against itself would give a Neutral FID of 0.
    assert one["fid_neutral"] > 0.05
    assert lines == [f"judges on real styled gestures: FID {one['fid_styled']:.3f} styled vs "
                     f"{one['fid_neutral']:.3f} Neutral against 40 Neutral clips (ratio {one['fid_ratio']:.2f})"]
    assert fid_ceiling(scorer, fid_gestures, 40, 30, repeats=3, log=lambda _: None) == \
        fid_ceiling(scorer, fid_gestures, 40, 30, repeats=3, seed=0, log=lambda _: None) != \
        fid_ceiling(scorer, fid_gestures, 40, 30, repeats=3, seed=1, log=lambda _: None)
    assert fid_ceiling(scorer, fid_gestures, 40, 30, log=lambda _: None)["fid_repeats"] == 10


@pytest.mark.parametrize("sizes", [(1, 30, 1), (40, 1, 1), (4000, 1001, 1), (40, 30, 0)])
def test_fid_ceiling_sizes_without_a_covariance_or_a_draw_or_past_the_folders_ids_are_refused(tmp_path, sizes):
    from hyperlora_core.eval.ceiling import fid_ceiling

    with pytest.raises(ValueError) as err:
        fid_ceiling(None, tmp_path / "x", *sizes)
    assert str(err.value) == ("n_reference, n_generated, repeats: expected at least 2, 2 and 1, at most 5000 clips "
                              f"together, found {sizes[0]}, {sizes[1]} and {sizes[2]}")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("sizes", [(2, 2), (4000, 1000)], ids=["smallest", "largest"])
def test_fid_ceiling_sizes_at_the_limits_are_taken(fid_gestures, tmp_path, sizes):
    from hyperlora_core.eval.ceiling import fid_ceiling

    # The folder holds 70 clips a style, so these sizes get as far as the folder's check, which names its arguments.
    shutil.copytree(fid_gestures, tmp_path / "copy")
    with pytest.raises(InputError) as err:
        fid_ceiling(ShiftScorer(fid_gestures, 1.0), tmp_path / "copy", *sizes, repeats=1, log=lambda _: None)
    assert err.value.problem == "holds style contents of other arguments"
    assert json.loads(err.value.expected)["per_style"] == sum(sizes)


def test_the_report_puts_the_fid_ceiling_beside_the_stylized_fid_ratio(tmp_path):
    from hyperlora_core.eval.ceiling import ceiling_lines

    results = {"1": {"fid": 0.264, "r_precision_top3": 0.45}, "6": {"fid": 0.055, "r_precision_top3": 0.75}}
    ceiling = {"clips_styled": 608, "clips_neutral": 32, "repeats": 20, "r_precision_top3_neutral": 0.938,
               "r_precision_top3_styled": 0.506, "ratio": 0.54, "mm_dist_neutral": 0.3, "mm_dist_styled": 0.87,
               "per_style": {"Neutral": 0.938}, "fid_reference": 187, "fid_generated": 256, "fid_repeats": 10,
               "fid_neutral": 0.0209, "fid_neutral_sd": 0.0048, "fid_styled": 0.1930, "fid_styled_sd": 0.013,
               "fid_ratio": 9.23}
    fid_line = ("FID against 187 other Neutral clips of the same actions (the test set's size), 256 clips a draw (a "
                "row's size), mean ± sd over 10 draws: Neutral clips 0.021 ± 0.005, styled clips 0.193 ± 0.013. A "
                "stylizer whose clips were exactly these would score 9.2× the backbone's FID")
    assert fid_line + "; row 1 scores 4.8×." in ceiling_lines(ceiling, 0.6, 0.264 / 0.055)
    # the FID paragraph goes between the R-Precision lines and the per-style table, after a blank line
    without = ceiling_lines({k: v for k, v in ceiling.items() if not k.startswith("fid")}, 0.6)
    table = without.index("| style | R-Prec top-3 |") - 1
    assert ceiling_lines(ceiling, 0.6, 0.264 / 0.055) == \
        without[:table] + ["", fid_line + "; row 1 scores 4.8×."] + without[table:]
    assert fid_line + "." in ceiling_lines(ceiling, 0.6)
    assert not any("FID" in line for line in ceiling_lines({k: v for k, v in ceiling.items()
                                                             if not k.startswith("fid")}, 0.6, 4.8))
    assert ("- stylized FID against the backbone's: 0.264 (row 1) vs 0.055 (row 6), ratio 4.8; real styled clips "
            "score 9.2× real Neutral ones against Neutral clips on this evaluator (the ceiling, below)") \
        in directions(results, ceiling)
    assert "- stylized FID against the backbone's: 0.264 (row 1) vs 0.055 (row 6), ratio 4.8" in directions(results)
    write_report(tmp_path, results, TABLE_ROWS, [], {"corpus": "c", "prompts": 4, "steps": 2}, ceiling=ceiling)
    assert fid_line + "; row 1 scores 4.8×." in (tmp_path / "report.md").read_text()


@pytest.mark.filterwarnings("ignore:Matrix is singular")  # a zero covariance, on purpose
def test_a_judge_that_sees_every_neutral_clip_alike_gives_no_fid_ratio(fid_gestures):
    from hyperlora_core.eval.ceiling import fid_ceiling

    scorer = ShiftScorer(fid_gestures, 3.0)
    feats, _, styles = styled_clips(fid_gestures)
    for f, s in zip(feats, styles):
        if s == NEUTRAL:
            scorer.vec[f[:196].tobytes()] = np.zeros(4)
    c = fid_ceiling(scorer, fid_gestures, 40, 30, repeats=2, log=lambda _: None)
    assert c["fid_neutral"] == 0.0 and c["fid_styled"] > 9.0 and np.isnan(c["fid_ratio"])
