"""The style ladder measures style on real clips and on every model stage, against Neutral."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.data.corpus.mixtures import Blend, write_style_mixtures
from hyperlora_core.data.corpus.styles import STYLE_NAMES
from hyperlora_core.diffusion import SamplerConfig
from hyperlora_core.eval.ladder import (HELD_OUT_GROUP, LadderConfig, blend_style_clips, corpus_style_clips,
                                        ladder_markdown, mark_held_out, parse_variant, run_ladder)
from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig

ALL_CONTENTS = ("FW", "BW", "FR", "BR", "SW", "SR", "ID", "TR1")


@pytest.fixture(scope="module")
def ladder_report(tiny_corpus):
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched", "ArmsAboveHead"], ALL_CONTENTS)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()  # the adapter starts at ΔW = 0
    cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,),
                       sampler=SamplerConfig(guidance_lambda=0.75))
    return run_ladder(bundle, styles, neutral, cfg, classifier=None, log=lambda m: None)


def test_the_real_rung_is_the_corpus_effect_and_it_has_the_styles_sign(ladder_report):
    rows = {r["style"]: r for r in ladder_report["rows"]}
    assert set(rows) == {"Crouched", "ArmsAboveHead"}
    assert rows["Crouched"]["corpus_effect"] < -0.05  # crouched pelvis sits lower than Neutral's
    assert rows["ArmsAboveHead"]["corpus_effect"] > 0.3  # wrists above the head
    for r in rows.values():
        assert r["ratio"]["real"] == pytest.approx(1.0)


def test_an_adapter_that_does_nothing_shows_no_style_on_any_model_rung(ladder_report):
    for r in ladder_report["rows"]:
        # ΔW = 0: the stylized x̂0 equals the backbone's, and v_ts = v_t so samples equal unstylized ones
        assert r["ratio"]["x0@999/adapter"] == pytest.approx(r["ratio"]["x0@999/backbone"], abs=1e-9)
        assert r["x0_mse"]["999/adapter"] == pytest.approx(r["x0_mse"]["999/backbone"], rel=1e-6)
        # (up to float rounding: the stylized rows run in a 3B-row batch, the unstylized in a 2B-row one)
        assert r["ratio"]["no_cfg"] == pytest.approx(0.0, abs=1e-5)
        assert r["ratio"]["cfg"] == pytest.approx(0.0, abs=1e-5)
        assert np.isfinite(r["ratio"]["vae"]) and np.isfinite(r["ratio"]["guided"])


def test_the_report_names_the_first_rung_where_style_is_lost(ladder_report):
    summary = ladder_report["summary"]["seen"]
    assert summary["first_rung_below_half"] in ("vae", "no_cfg", "cfg", "guided")
    md = ladder_markdown(ladder_report)
    assert "| Crouched | pelvis_height |" in md and "first rung below 0.5" in md


def test_with_a_reference_fit_a_zero_adapter_moves_the_sampled_rungs_and_the_model_rungs_stay(tiny_corpus,
                                                                                             ladder_report):
    # f_ψ gives ΔW = 0, but the fit moves the factors off zero on the reference itself: the sampled rungs change,
    # while the teacher-forced x̂0 rungs (f_ψ's update, not the fit's) do not
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched"], ALL_CONTENTS)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,), sampler=SamplerConfig(
        guidance_lambda=0.75, reference_fit_steps=3, reference_fit_lr=1e-1, reference_fit_batch=1,
        reference_fit_prompt="caption"))
    row = run_ladder(bundle, styles, neutral, cfg, classifier=None, log=lambda m: None)["rows"][0]
    plain = next(r for r in ladder_report["rows"] if r["style"] == "Crouched")
    assert row["ratio"]["cfg"] != pytest.approx(0.0, abs=1e-4)
    assert row["ratio"]["x0@999/adapter"] == pytest.approx(plain["ratio"]["x0@999/adapter"], abs=1e-9)


def test_missing_styles_are_named(tiny_corpus):
    with pytest.raises(InputError, match="Zombie"):
        corpus_style_clips(tiny_corpus / "100style", ["Zombie"], contents=("XX",))
    assert "Neutral" in STYLE_NAMES


def test_styles_a_recipe_held_out_are_summarised_apart_from_the_seen_ones(tiny_corpus):
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched", "ArmsAboveHead"], ALL_CONTENTS)
    assert mark_held_out(styles, ["ArmsAboveHead", "Zombie"]) == ["ArmsAboveHead"]  # Zombie has no row here
    assert mark_held_out(styles, ["ArmsAboveHead"]) == []  # already moved
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,))
    report = run_ladder(bundle, styles, neutral, cfg, classifier=None, log=lambda m: None)
    assert list(report["summary"]) == ["seen", HELD_OUT_GROUP]
    md = ladder_markdown(report)
    assert f"| ArmsAboveHead ({HELD_OUT_GROUP}) |" in md and "| Crouched | pelvis_height |" in md
    assert f"- {HELD_OUT_GROUP} styles, median effect ratio:" in md


def test_held_out_blends_get_one_row_per_parent_statistic_in_a_group_of_their_own(tiny_corpus, tmp_path):
    blends = [Blend("MixCrouchedArmsAboveHead", 100, ("Crouched", "ArmsAboveHead"), (0.9, 0.9)),
              Blend("MixCrouchedStiff", 101, ("Crouched", "Stiff"), (0.8, 0.8))]  # Stiff has no statistic
    write_style_mixtures(tmp_path / "blends", 2, per_style=10, seed=1, blends=blends)
    rows = blend_style_clips(tmp_path / "blends", blends)
    assert [(r.style, r.statistic) for r in rows] == [("MixCrouchedArmsAboveHead", "pelvis_height"),
                                                       ("MixCrouchedArmsAboveHead", "wrist_above_head"),
                                                       ("MixCrouchedStiff", "pelvis_height")]
    assert all(set(r.contents) <= {"FW", "BW", "SW"} and len(r.clips) == 4 for r in rows)
    _, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched"], ALL_CONTENTS)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,))
    report = run_ladder(bundle, rows[:2], neutral, cfg, classifier=None, log=lambda m: None)
    assert list(report["summary"]) == ["held-out blend"]
    pelvis, wrists = report["rows"]
    assert pelvis["corpus_effect"] < -0.05 and wrists["corpus_effect"] > 0.3  # the blend's clips carry both parents
    assert np.isnan(pelvis["top1"]["real"])  # no classifier knows a blend
    md = ladder_markdown(report)
    assert "| MixCrouchedArmsAboveHead (held-out blend) | wrist_above_head |" in md
    assert "- held-out blend styles, median effect ratio:" in md and "classifier" not in md
    with pytest.raises(InputError, match="a blend needs two walking clips") as err:
        blend_style_clips(tmp_path / "blends", blends, contents=("XX",))
    assert err.value.field == "MixCrouchedArmsAboveHead"


def test_a_variant_is_one_more_sampled_rung_and_equals_the_guided_rung_when_it_changes_nothing(tiny_corpus,
                                                                                             ladder_report):
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched"], ALL_CONTENTS)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    base = SamplerConfig(guidance_lambda=0.75)
    cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,), sampler=base,
                       variants=(parse_variant("same:w_text=7.5", base),
                                 parse_variant("s2:style_cfg=stylized,w_text=2,style_guidance=false", base)))
    report = run_ladder(bundle, styles, neutral, cfg, classifier=None, log=lambda m: None)
    row = report["rows"][0]
    assert row["ratio"]["same"] == pytest.approx(row["ratio"]["guided"], abs=1e-9)
    plain = next(r for r in ladder_report["rows"] if r["style"] == "Crouched")
    assert row["ratio"]["guided"] == pytest.approx(plain["ratio"]["guided"], abs=1e-9)  # the rungs are untouched
    assert report["config"]["variants"]["s2"]["style_cfg"] == "stylized"
    assert "s2" in report["summary"]["seen"]["median_ratio"]
    assert "| guided | same | s2 |" in ladder_markdown(report).splitlines()[0]
    assert report["config"]["variants"]["same"]["steps"] == 2  # recorded as run, not at the base sampler's steps
    ci = row["ratio_ci95"]
    assert set(ci) == {"no_cfg", "cfg", "guided", "same", "s2"} and all(np.isfinite(v) and v >= 0 for v in ci.values())
    assert ci["same"] == pytest.approx(ci["guided"], abs=1e-9)
    assert f"| Crouched | {row['ratio']['no_cfg']:+.2f} ± {ci['no_cfg']:.2f} |" in ladder_markdown(report)


def test_the_interval_is_the_paired_normal_half_width_and_needs_two_walks():
    from hyperlora_core.eval.ladder import _paired_half_width

    d = np.array([0.01, 0.03, -0.02, 0.04])
    assert _paired_half_width(d) == pytest.approx(1.96 * np.std(d, ddof=1) / 2.0)
    assert np.isnan(_paired_half_width(np.array([0.5])))


def test_variants_share_a_fit_with_the_rungs_and_a_different_fit_gives_different_tables(tiny_corpus):
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched"], ALL_CONTENTS)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    base = SamplerConfig(guidance_lambda=0.75, reference_fit_steps=3, reference_fit_lr=1e-1, reference_fit_batch=1,
                         reference_fit_prompt="caption")
    cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,), sampler=base,
                       variants=(parse_variant("again:w_text=7.5", base),
                                 parse_variant("nofit:reference_fit_steps=0", base)))
    row = run_ladder(bundle, styles, neutral, cfg, classifier=None, log=lambda m: None)["rows"][0]
    assert row["ratio"]["again"] == pytest.approx(row["ratio"]["guided"], abs=1e-9)
    assert row["ratio"]["nofit"] != pytest.approx(row["ratio"]["guided"], abs=1e-4)  # f_ψ's ΔW = 0, not the fit's


@pytest.mark.parametrize("text, names", [
    ("nocolon", "nocolon"), ("x:w_txt=2", "x.w_txt"), ("x:w_text=two", "x.w_text"),
    ("x:style_cfg=sideways", "x"), ("x:style_guidance=maybe", "x.style_guidance")])
def test_a_bad_variant_is_refused_naming_it(text, names):
    with pytest.raises(InputError, match=names.replace(".", r"\.")):
        parse_variant(text, SamplerConfig())


def test_a_variant_may_not_take_a_rungs_name():
    with pytest.raises(ValueError, match="variants"):
        LadderConfig(variants=(("cfg", SamplerConfig()),))


def test_the_no_cfg_rung_has_no_text_guidance_whatever_the_style_rows_weight(tiny_corpus):
    styles, neutral = corpus_style_clips(tiny_corpus / "100style", ["Crouched"], ALL_CONTENTS)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    rows = {}
    for w in (None, 2.0):
        base = SamplerConfig(guidance_lambda=0.75, style_cfg="stylized", w_text_stylized=w, reference_fit_steps=2,
                             reference_fit_lr=1e-1, reference_fit_batch=1)
        cfg = LadderConfig(clips_per_style=2, frames=40, steps=2, timesteps=(999,), sampler=base)
        rows[w] = run_ladder(bundle, styles, neutral, cfg, classifier=None, log=lambda m: None)["rows"][0]["ratio"]
    assert rows[2.0]["no_cfg"] == pytest.approx(rows[None]["no_cfg"], abs=1e-9)
    assert rows[2.0]["cfg"] != pytest.approx(rows[None]["cfg"], abs=1e-4)


def test_a_variant_reads_its_values_as_sampler_flags_do_optional_fields_included():
    name, s = parse_variant("s2:style_cfg=stylized,w_text_stylized=2,style_guidance=false", SamplerConfig())
    assert (name, s.style_cfg, s.w_text_stylized, s.style_guidance) == ("s2", "stylized", 2.0, False)
    assert parse_variant("u:w_text_stylized=none", SamplerConfig(w_text_stylized=2.0))[1].w_text_stylized is None
