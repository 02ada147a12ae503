"""The evaluation command's own arguments: a guidance window reaches every row's sampler, a bad one stops it early."""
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
