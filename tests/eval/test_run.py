"""The evaluation command's own arguments: a guidance window or a reference fit reaches every row's sampler, a bad
one stops it early."""
import dataclasses

import pytest

from hyperlora_core.eval.protocol import TABLE_ROWS, EvalSettings, row_config
from hyperlora_core.eval.run import guidance_window, main
from hyperlora_core.diffusion.config import SamplerConfig


def test_a_guidance_window_is_start_and_end_and_reaches_every_guided_row():
    assert guidance_window("0,0.5") == (0.0, 0.5) and guidance_window("0.0,1.0") == (0.0, 1.0)
    s = EvalSettings(out="/tmp/e", corpus="/tmp/c", sampler=dataclasses.replace(
        SamplerConfig(), guidance_start=0.0, guidance_end=0.5))
    rows = {r.key: r for r in TABLE_ROWS}
    for key in ("1", "2", "5a"):
        cfg = row_config(s, rows[key]).sampler_config()
        assert (cfg.guidance_start, cfg.guidance_end) == (0.0, 0.5)


@pytest.mark.parametrize("text", ["0.6,0.2", "0.5", "a,b", "0,1.5"])
def test_a_bad_guidance_window_is_refused_before_any_row_runs(text, capsys, tmp_path):
    with pytest.raises(ValueError, match="START"):
        guidance_window(text)
    assert main(["--out", str(tmp_path / "e"), "--guidance-window", text, "--rows", "6"]) == 2
    err = capsys.readouterr().err
    assert "--guidance-window" in err and repr(text) in err and not (tmp_path / "e").exists()


def test_the_reference_fit_flags_reach_every_rows_sampler_and_a_bad_one_is_refused(capsys, tmp_path):
    from hyperlora_core.eval.run import _parser, _settings

    args = _parser().parse_args(["--reference-fit-steps", "300", "--reference-fit-batch", "2",
                                 "--reference-fit-prompt", "caption"])
    s = _settings(args, tmp_path, tmp_path / "c", (0.0, 1.0))
    for row in (r for r in TABLE_ROWS if r.adapter in ("supcon", "none")):  # the rows with no extra bundle
        cfg = row_config(s, row).sampler_config()
        assert (cfg.reference_fit_steps, cfg.reference_fit_batch, cfg.reference_fit_lr,
                cfg.reference_fit_prompt) == (300, 2, 1e-3, "caption")
    default = _settings(_parser().parse_args([]), tmp_path, tmp_path, (0.0, 1.0)).sampler
    assert default == EvalSettings().sampler  # the flags' defaults are the embedded bundle's measured sampler
    off = _settings(_parser().parse_args(["--reference-fit-steps", "0", "--style-cfg", "paper"]), tmp_path, tmp_path,
                    (0.0, 1.0)).sampler
    assert (off.reference_fit_steps, off.style_cfg) == (0, "paper")
    gated = _settings(_parser().parse_args(["--reference-fit-gate"]), tmp_path, tmp_path, (0.0, 1.0)).sampler
    assert gated.reference_fit_gate and gated.reference_fit_steps == default.reference_fit_steps
    assert not _settings(_parser().parse_args(["--no-reference-fit-gate"]), tmp_path, tmp_path,
                         (0.0, 1.0)).sampler.reference_fit_gate
    assert main(["--out", str(tmp_path / "e"), "--reference-fit-steps", "-3", "--rows", "6"]) == 2
    err = capsys.readouterr().err
    assert "SamplerConfig.reference_fit_steps" in err and "-3" in err and not (tmp_path / "e").exists()


def test_the_judges_flag_takes_train_or_shipped_and_defaults_to_training():
    import pytest

    from hyperlora_core.eval.run import _parser

    assert _parser().parse_args([]).judges == "train"
    assert _parser().parse_args(["--judges", "shipped"]).judges == "shipped"
    with pytest.raises(SystemExit):
        _parser().parse_args(["--judges", "mine"])
