"""``python jobs/diagnose.py --gait``: the gait probe of a bundle as a command, with the sampler's foot guidance."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path


REPO = Path(__file__).resolve().parents[2]


def _diagnose():
    spec = importlib.util.spec_from_file_location("diagnose_job", REPO / "jobs" / "diagnose.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_gait_probe_runs_with_fewer_steps_than_its_renoise_levels_and_records_foot_guidance(tiny_corpus, tmp_path,
                                                                                               capsys):
    main = _diagnose().main
    args = ["--gait", "--steps", "2", "--corpus", str(tiny_corpus), "--threads", "1"]
    assert main(args + ["--out", str(tmp_path / "plain")]) == 0
    assert main(args + ["--foot-lambda", "1", "--out", str(tmp_path / "foot")]) == 0
    plain, foot = (json.loads((tmp_path / d / "gait.json").read_text()) for d in ("plain", "foot"))
    assert (plain["foot_lambda"], foot["foot_lambda"]) == (0.0, 1.0)
    assert plain["renoise_skipped"] == [3, 6, 9, 12, 15]  # the default levels assume 20 steps
    assert "foot-contact guidance λ 1 on every sampled row" in (tmp_path / "foot" / "gait.md").read_text()
    assert "foot-contact guidance" not in (tmp_path / "plain" / "gait.md").read_text()
    # the guidance moves the sampled rows and leaves the real walks' rows alone
    assert foot["rows"]["w_text 3"]["clips"] != plain["rows"]["w_text 3"]["clips"]
    assert foot["rows"]["real walks"] == plain["rows"]["real walks"]
    assert "skipped: the sampler has 2 steps" in capsys.readouterr().out


def test_the_blend_ladder_measures_held_out_blends_that_embedded_mix_does_not_train_on(tiny_corpus, tmp_path):
    from hyperlora_core.data.corpus.mixtures import plan_blends
    from hyperlora_core.training.recipe import RECIPES

    out = tmp_path / "blends"
    args = ["--blends", "1", "--clips", "2", "--steps", "2", "--scorers", "none", "--corpus", str(tiny_corpus),
            "--threads", "1", "--out", str(out)]
    assert _diagnose().main(args) == 0
    report = json.loads((out / "ladder_blends.json").read_text())
    assert not (out / "ladder.json").exists()
    styles = {r["style"] for r in report["rows"]}
    assert list(report["summary"]) == ["held-out blend"] and len(styles) == 1
    training = {b.name for b in plan_blends(RECIPES["embedded-mix"].style_mixtures)}
    assert not styles & training
    marker = json.loads((out / "held_out_blends" / "mixtures.json").read_text())
    assert [b["name"] for b in marker["blends"]] == sorted(styles)
    assert all(r["clips"] == 2 and r["statistic"] for r in report["rows"])


def test_the_encoder_probe_holds_out_the_bundles_own_unseen_styles_by_default(tiny_corpus, tmp_path):
    from hyperlora_core.models.bundle import ModelBundle
    from hyperlora_core.models.config import ModelConfig

    weights = tmp_path / "bundle"
    ModelBundle.create(ModelConfig.embedded(), seed=0).save(weights)
    (weights / "training_report.json").write_text(json.dumps({"recipe": "embedded-val"}))
    out = tmp_path / "probe"
    args = ["--encoder-probe", "--clips", "2", "--weights", str(weights), "--corpus", str(tiny_corpus), "--threads", "1",
            "--out", str(out)]
    assert _diagnose().main(args) == 0
    report = json.loads((out / "encoder_probe.json").read_text())
    from hyperlora_core.data import Style100
    from hyperlora_core.data.corpus.styles import VALIDATION_STYLES

    unseen = Style100(tiny_corpus / "100style").unseen_styles()
    assert unseen
    assert report["held_out"] == sorted(set(unseen) | set(VALIDATION_STYLES))
    assert {r["style"] for r in report["rows"] if r["held_out"]} <= set(report["held_out"])
    assert "(held out)" in (out / "encoder_probe.md").read_text()
    assert _diagnose().main(args[:-1] + [str(tmp_path / "two"), "--held-out", "Crouched"]) == 0
    assert json.loads((tmp_path / "two" / "encoder_probe.json").read_text())["held_out"] == ["Crouched"]


def test_the_film_oracle_refuses_a_style_without_a_defining_statistic_naming_the_choices(tiny_corpus, tmp_path,
                                                                                        capsys):
    args = ["--film-oracle", "Robot", "--corpus", str(tiny_corpus), "--threads", "1", "--out", str(tmp_path)]
    assert _diagnose().main(args) == 2
    out = capsys.readouterr().out
    assert "error: --film-oracle: 'Robot' has no defining statistic; expected one of [" in out and "'WideLegs'" in out


def test_a_bad_ladder_variant_is_refused_before_anything_loads_naming_the_setting(tmp_path, capsys):
    args = ["--variant", "s2:style_cfg=stylized,w_txt=2", "--weights", str(tmp_path / "no-such-bundle"),
            "--out", str(tmp_path)]
    assert _diagnose().main(args) == 2
    err = capsys.readouterr().err
    assert "s2.w_txt" in err and "w_text" in err
