"""The gait probe measures skating, speed, stance-foot speed and toe lift in the joints."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.eval.gait import GaitConfig, gait_markdown, gait_statistics, run_gait_probe
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig


def _translating(frames: int, speed: float, toe_height: float, toes_move: bool) -> np.ndarray:
    """A rigid body at 1 m moving along x at ``speed`` m/s (20 fps) with both toes at ``toe_height``."""
    t = np.arange(frames)[:, None] / 20.0
    j = np.zeros((frames, 22, 3))
    j[:, :, 1] = 1.0
    j[:, :, 0] = speed * t
    j[:, [10, 11], 1] = toe_height
    if not toes_move:
        j[:, [10, 11], 0] = 0.0
    return j


def test_toes_sliding_on_the_floor_skate_at_the_body_speed():
    s = gait_statistics(_translating(40, 1.0, 0.02, toes_move=True))
    assert s["fsr"] == 1.0 and s["root_speed"] == pytest.approx(1.0) and s["stance_speed"] == pytest.approx(1.0)
    assert s["toe_height_p95"] == pytest.approx(0.02)
    assert s["plant_ratio"] == pytest.approx(0.0, abs=1e-9)  # carried along with the body


def test_planted_toes_do_not_skate_and_lifted_toes_have_no_stance_speed():
    planted = gait_statistics(_translating(40, 1.0, 0.0, toes_move=False))
    assert planted["fsr"] == 0.0 and planted["stance_speed"] == 0.0 and planted["root_speed"] == pytest.approx(1.0)
    assert planted["plant_ratio"] == pytest.approx(1.0)  # the body passes over the foot at its own speed
    lifted = gait_statistics(_translating(40, 1.0, 0.2, toes_move=True))
    assert lifted["fsr"] == 0.0 and np.isnan(lifted["stance_speed"]) and lifted["toe_height_p95"] == pytest.approx(0.2)
    assert np.isnan(lifted["plant_ratio"])


def test_the_probe_reports_each_cfg_weight_and_the_real_walks(tiny_corpus):
    from hyperlora_core.eval.ladder import corpus_style_clips

    _, neutral = corpus_style_clips(tiny_corpus / "100style", ["Neutral"], ("FW", "BW", "SW", "FR", "BR", "SR", "ID", "TR1"))
    real = list(neutral.clips)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    cfg = GaitConfig(prompts=("a person walks forward.", "a person runs forward."), frames=40, steps=2,
                     w_texts=(3.0, 1.0))
    report = run_gait_probe(bundle, cfg, real, log=lambda m: None)
    assert list(report["rows"]) == ["w_text 3", "w_text 1", "real walks", "real walks, phase-averaged latents (shift 2)"]
    assert [len(r["clips"]) for r in report["rows"].values()] == [2, 2, len(real), len(real)]
    for row in report["rows"].values():
        assert row["fsr_mean"] == pytest.approx(np.mean([c["fsr"] for c in row["clips"]]), abs=1e-4)
    assert report["rows"]["real walks"]["fsr_mean"] == 0.0  # the corpus's walks plant their feet
    assert report["rows"]["real walks"]["plant_ratio_median"] == pytest.approx(1.0, abs=0.15)
    # the averaged row drops the wrapped-around latent frames; with no shift nothing is averaged or dropped
    from hyperlora_core.eval.gait import phase_averaged

    shifted, same = phase_averaged(bundle, real[:2], 2), phase_averaged(bundle, real[:2], 0)
    assert [j.shape[0] for j in shifted] == [(len(f) // 4 - 2) * 4 for f in real[:2]]
    assert [j.shape[0] for j in same] == [len(f) // 4 * 4 for f in real[:2]]
    assert not np.allclose(shifted[0], same[0][8:])
    md = gait_markdown(report)
    assert "| real walks, phase-averaged latents (shift 2) |" in md
    assert "| w_text 3 |" in md and "| real walks | 0.000 |" in md
