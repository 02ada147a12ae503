"""The gait probe measures skating, speed, stance-foot speed and toe lift in the joints."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.eval.gait import (HIGH_BAND, PEAK_BINS, GaitConfig, gait_markdown, gait_statistics, latent_spectrum,
                                      renoised, run_gait_probe, spectrum_statistics)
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
    real = list(neutral.clips) + [np.asarray(neutral.clips[0])[:24]]  # one walk shorter than the probe's clips
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    cfg = GaitConfig(prompts=("a person walks forward.", "a person runs forward."), frames=40, steps=2,
                     w_texts=(3.0, 1.0), renoise_steps=(0, 1, 2, 5))  # a 2-step sampler has no steps 2 and 5
    long = [f for f in real if len(f) >= 40]
    assert 0 < len(long) < len(real)  # the renoised rows take only the walks as long as the probe's clips
    logged = []
    report = run_gait_probe(bundle, cfg, real, ["a person walks forward."] * len(real), log=logged.append)
    assert report["renoise_skipped"] == [2, 5]
    assert "gait: renoise steps 2, 5 skipped: the sampler has 2 steps" in logged
    assert list(report["rows"]) == ["w_text 3", "w_text 1", "real walks", "real walks, phase-averaged latents (shift 2)",
                                    "real walks renoised to step 0 (t = 500), no CFG",
                                    "real walks renoised to step 1 (t = 0), no CFG"]
    assert [len(r["clips"]) for r in report["rows"].values()] == [2, 2, len(real), len(real), len(long), len(long)]
    for name in ("w_text 3", "real walks", "real walks renoised to step 1 (t = 0), no CFG"):
        assert 0 < report["rows"][name]["peak_share"] <= 1 and report["rows"][name]["high_band_power_per_bin"] > 0
    assert "peak_share" not in report["rows"]["real walks, phase-averaged latents (shift 2)"]
    with pytest.raises(ValueError, match="1 captions for"):
        run_gait_probe(bundle, cfg, real, ["a person walks forward."], log=lambda m: None)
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
    assert f"power per frequency above {HIGH_BAND} cycles per latent frame" in md


def test_the_latent_spectrum_puts_a_sinusoid_in_its_own_bin_and_ignores_the_mean():
    T = 40
    z = np.zeros((2, T, 7, 16))
    z[:, :, 3, 5] = 2.0 + 1.5 * np.cos(2 * np.pi * 7 * np.arange(T) / T)  # 7 cycles: 0.175 per latent frame, a walk
    z[1, :, 0, 0] = 4.0  # a constant: no power
    spec = latent_spectrum(torch.from_numpy(z))
    assert spec.shape == (2, T // 2 + 1)
    assert np.allclose(spec[:, 7], (1.5 * T / 2) ** 2) and np.delete(spec, 7, axis=1).max() < 1e-9


def test_a_rhythm_concentrates_the_spectrum_and_noise_spreads_it():
    T, F = 40, 21
    rhythm = np.zeros((3, F))
    rhythm[:, 7], rhythm[:, 8], rhythm[:, 14] = 90.0, 6.0, 4.0  # a walk: 3 bins hold everything
    assert spectrum_statistics(rhythm, T) == pytest.approx({"peak_share": 1.0, "high_band_power_per_bin": 4.0 / 8})
    flat = np.ones((3, F))  # white: every bin alike; bins 13..20 lie above 0.3 cycles per latent frame
    assert spectrum_statistics(flat, T) == pytest.approx({"peak_share": PEAK_BINS / (F - 1), "high_band_power_per_bin": 1.0})
    flat[:, 0] = 1e6  # the constant bin never counts as a peak
    assert spectrum_statistics(flat, T)["peak_share"] == pytest.approx(PEAK_BINS / (F - 1))
    mixed = np.stack([rhythm[0], flat[0], flat[0]])  # medians over clips
    assert spectrum_statistics(mixed, T)["peak_share"] == pytest.approx(PEAK_BINS / (F - 1))


def test_a_walk_renoised_to_the_last_step_comes_back_as_itself_and_from_the_first_as_something_else(tiny_corpus):
    from hyperlora_core.diffusion import SamplerConfig
    from hyperlora_core.diffusion.generate import encode_motion
    from hyperlora_core.diffusion.constraints import decode_latents
    from hyperlora_core.eval.ladder import corpus_style_clips
    from hyperlora_core.motion.recover import features_to_joints

    _, neutral = corpus_style_clips(tiny_corpus / "100style", ["Neutral"])
    walks = [np.asarray(f)[:40] for f in neutral.clips if len(f) >= 40][:2]
    texts = ["a person walks forward."] * len(walks)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=0).eval()
    z0, lat_len = encode_motion(bundle, walks)
    with torch.no_grad():
        recon = [features_to_joints(f.numpy()) for f in bundle.denormalize(decode_latents(bundle.vae, z0, lat_len))]
    cfg = SamplerConfig(steps=4, w_text=1.0)
    last, z_last = renoised(bundle, walks, texts, 3, cfg)  # t = 0: ᾱ = 0.99915
    first, z_first = renoised(bundle, walks, texts, 0, cfg)
    err = lambda js: max(float(np.abs(j - r).max()) for j, r in zip(js, recon))  # noqa: E731
    assert float((z_last - z0).abs().max()) < 0.3 < float((z_first - z0).abs().max())
    assert err(last) < err(first)
    again, _ = renoised(bundle, walks, texts, 0, cfg)
    assert all(np.array_equal(a, b) for a, b in zip(again, first))  # seeded noise: the same clips
    other, _ = renoised(bundle, walks, texts, 0, cfg, seed=5)
    assert not np.allclose(other[0], first[0])
    with pytest.raises(ValueError, match="2 captions for 1 walks"):
        renoised(bundle, walks[:1], ["a", "b"], 0, cfg)
