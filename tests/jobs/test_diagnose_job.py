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
