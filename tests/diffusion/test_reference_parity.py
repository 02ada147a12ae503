"""Parity of the reverse process and the DDIM inversion with the reference implementation (style-salad's
``Text2StylizedMotion``, diffusers' DDIMScheduler), on the fixtures of ``tests/fixtures/reference/``
(README.md there says how they were made). The reference's checkpoints are loaded through our
real-checkpoint loaders; every comparison is to 1e-4 of the output's scale (max |ours - ref| / max |ref|).

The style-guidance move is compared with ``SamplerConfig(guidance_rule="reference")``; the paper's rule
(our default, docs/design.md "Where we differ from the reference") is not the reference's.
"""
from __future__ import annotations

import copy

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from hyperlora_core.diffusion import SamplerConfig, StylizedSampler, cfg3_combine
from hyperlora_core.diffusion.inversion import ddim_invert
from hyperlora_core.diffusion.schedule import DDIMSchedule
from hyperlora_core.models.checkpoint import load_hyperlora_adapter, load_salad_checkpoint
from hyperlora_core.models.config import (DenoiserConfig, HyperLoRAConfig, ModelConfig, StyleEncoderConfig,
                                          TextEncoderConfig, VAEConfig)

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "reference"
TOL = 1e-4
STEPS = 10
W_TEXT, W_STYLE = 7.5, 1.5  # the reference's configs/ours.yaml text_weight / style_weight

VAE_CFG = VAEConfig(latent_dim=32)
DEN_CFG = DenoiserConfig(latent_dim=32, width=32, n_heads=4, ff_dim=64, n_layers=3, activation="gelu",
                         text_dim=512)
MODEL_CFG = ModelConfig(
    vae=VAE_CFG, denoiser=DEN_CFG,
    style_encoder=StyleEncoderConfig(latent_dim=32, hidden_dim=16, style_dim=16, num_layers=4),
    hyperlora=HyperLoRAConfig(style_dim=16, hidden_dim=32, rank=2, scale=1.0),
    text_encoder=TextEncoderConfig(dim=512),
)


def relative_error(ours: torch.Tensor, ref: torch.Tensor) -> float:
    assert ours.shape == ref.shape, (tuple(ours.shape), tuple(ref.shape))
    return float((ours.double() - ref.double()).abs().max() / ref.double().abs().max())


def assert_matches(ours: torch.Tensor, ref: torch.Tensor, what: str) -> None:
    err = relative_error(ours, ref)
    assert err < TOL, f"{what}: max relative difference {err:.3e} >= {TOL:.0e}"


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def models():
    vae = load_salad_checkpoint(FIXTURES / "vae_net_best_fid.tar", "vae", VAE_CFG)
    den = load_salad_checkpoint(FIXTURES / "denoiser_net_best_fid.tar", "denoiser", DEN_CFG)
    style_encoder, hyperlora = load_hyperlora_adapter(FIXTURES / "hyperlora_adapter.ckpt", MODEL_CFG)
    return vae, den, style_encoder, hyperlora


@pytest.fixture(scope="module")
def prompts():
    f = load_file(FIXTURES / "text_features.safetensors")
    n = sum(1 for k in f if k.startswith("feats."))
    return (torch.stack([f[f"feats.{i}"] for i in range(n)]),
            torch.stack([f[f"mask.{i}"] for i in range(n)]).bool())


class Run:
    """One reference reverse process: inputs, per-step record and outputs, plus our style embedding."""

    def __init__(self, name: str, models, prompts):
        vae, _, style_encoder, _ = models
        self.f = f = load_file(FIXTURES / f"{name}.safetensors")
        feats, masks = prompts
        idx = f["prompt_index"].long()
        self.text, self.text_mask = feats[idx], masks[idx]
        self.uncond, self.uncond_mask = feats[0:1], masks[0:1]  # prompt 0 is ""
        self.B, self.T = f["z_T"].shape[:2]
        self.latent_mask = torch.ones(self.B, self.T, dtype=torch.bool)  # full-length clips
        with torch.no_grad():
            self.style = style_encoder(vae.encode(f["style_motion"])[0])  # the VAE mean, our convention

    def z_entering(self, k: int) -> torch.Tensor:
        """The reference latent at the start of step k (before any guidance move)."""
        return self.f["z_T"] if k == 0 else self.f["z_step_out"][k - 1]

    def guided_v(self, models, z: torch.Tensor, k: int, t: int) -> torch.Tensor:
        """Our 3-way classifier-free-guided v at (z, t): uncond, text, text+style (HyperLoRA FiLM table)."""
        _, den, _, hyperlora = models
        tt = torch.full((self.B,), t, dtype=torch.long)
        lm = self.latent_mask
        film = hyperlora.film_table(self.style, den, torch.tensor([t]))[:, 0]
        v_u = den(z, tt, self.uncond.expand(self.B, -1, -1), self.uncond_mask.expand(self.B, -1), lm)
        v_t = den(z, tt, self.text, self.text_mask, lm)
        v_ts = den(z, tt, self.text, self.text_mask, lm, film=film)
        return cfg3_combine(v_u, v_t, v_ts, W_TEXT, W_STYLE)


@pytest.fixture(scope="module")
def cfg_run(models, prompts):
    return Run("sample_cfg", models, prompts)


@pytest.fixture(scope="module")
def guided_run(models, prompts):
    return Run("sample_guided", models, prompts)


# ---------------------------------------------------------------------------------------------- schedule

def test_the_sampler_visits_the_reference_timesteps(models, cfg_run):
    sampler = StylizedSampler(models[1], cfg=SamplerConfig(steps=STEPS))
    assert sampler.timesteps.tolist() == cfg_run.f["timesteps"].tolist() == [900, 800, 700, 600, 500, 400, 300,
                                                                             200, 100, 0]


# ---------------------------------------------------------------------------------------------- reverse process

def test_the_style_embedding_of_the_reference_clip_matches(cfg_run):
    assert_matches(cfg_run.style, cfg_run.f["style"], "style embedding of the style clip")


def test_a_10_step_reverse_process_with_3_way_guidance_matches_the_reference(models, cfg_run):
    """Fixed z_T, two prompts, one style clip per row, w_text 7.5 / w_style 1.5, no style-encoder
    guidance: every intermediate latent, the final latent and its decoded motion equal the reference's."""
    vae, den, style_encoder, hyperlora = models
    r = cfg_run
    cfg = SamplerConfig(steps=STEPS, w_text=W_TEXT, w_style=W_STYLE, style_guidance=False)
    sampler = StylizedSampler(den, style_encoder, hyperlora, cfg=cfg)
    out = sampler.sample(r.f["z_T"], r.latent_mask, r.text, r.text_mask, r.uncond, r.uncond_mask,
                         style=r.style, return_trajectory=True)
    for k in range(STEPS):
        assert_matches(out.trajectory[k], r.f["z_step_in"][k], f"latent entering step {k}")
    assert_matches(out.z0, r.f["z0"], "final latent")
    with torch.no_grad():
        assert_matches(vae.decode(out.z0), r.f["motion"], "decoded motion")


@pytest.mark.parametrize("run_name", ["cfg_run", "guided_run"])
def test_every_step_s_guided_prediction_matches_the_reference(models, run_name, request):
    """At the reference's own latent entering each step (before guidance), our 3-way guided v equals the
    v the reference used for that step's DDIM update -- with style-encoder guidance on, too, since both
    implementations keep the prediction made before the guidance move."""
    r = request.getfixturevalue(run_name)
    with torch.no_grad():
        for k, t in enumerate(r.f["timesteps"].tolist()):
            assert_matches(r.guided_v(models, r.z_entering(k), k, t), r.f["v"][k], f"guided v at step {k} (t={t})")


def test_a_reverse_process_with_the_reference_s_style_guidance_rule_matches_it(models, guided_run):
    """Style-encoder guidance every step (style-salad's "combined" mode: MSE of the unnormalised StyleMLP
    output against the unit target, unit-length move): every latent and the decoded motion match.

    Run in float64: the style encoder is a ReLU MLP, and at step 7 one pre-activation sits so close to 0
    that float32 rounding decides its side. Measured on an AMD EPYC host, float32 gives a guidance move 1.2e-2
    off the reference's (and the trajectory 1.3e-3 off from then on) while float64 gives it to 4.5e-7; the
    reference's float32 run happened to land on float64's side. The step-by-step checks above stay float32."""
    vae, den, style_encoder, hyperlora = (copy.deepcopy(m).double() for m in models)
    r = guided_run
    cfg = SamplerConfig(steps=STEPS, w_text=W_TEXT, w_style=W_STYLE, guidance_rule="reference")
    sampler = StylizedSampler(den, style_encoder, hyperlora, cfg=cfg)
    assert sampler.dtype == torch.float64
    out = sampler.sample(r.f["z_T"], r.latent_mask, r.text, r.text_mask, r.uncond, r.uncond_mask, style=r.style,
                         return_trajectory=True)
    assert out.z0.dtype == torch.float64
    for k in range(1, STEPS):
        assert_matches(out.trajectory[k], r.f["z_step_out"][k - 1], f"latent entering step {k}")
    assert_matches(out.z0, r.f["z0"], "final latent")
    with torch.no_grad():
        assert_matches(vae.decode(out.z0), r.f["motion"], "decoded motion")


def test_the_paper_s_style_guidance_rule_is_not_the_reference_s(models, guided_run):
    """Our default rule moves differently (this is the documented difference, not an accident)."""
    vae, den, style_encoder, hyperlora = models
    r = guided_run
    out = StylizedSampler(den, style_encoder, hyperlora, cfg=SamplerConfig(steps=STEPS, w_text=W_TEXT,
                          w_style=W_STYLE)).sample(r.f["z_T"], r.latent_mask, r.text, r.text_mask, r.uncond,
                                                   r.uncond_mask, style=r.style)
    assert relative_error(out.z0, r.f["z0"]) > 1e-2


def test_every_ddim_update_matches_the_reference_with_style_guidance_on(guided_run):
    """The DDIM update runs from the guided latent with the pre-guidance prediction (η = 0, v-prediction)."""
    r = guided_run
    sch = DDIMSchedule()
    for k, (t, t_prev) in enumerate(sch.step_pairs(STEPS)):
        z_next = sch.step(r.f["z_step_in"][k], r.f["v"][k], t, t_prev)
        assert_matches(z_next, r.f["z_step_out"][k], f"DDIM update of step {k} ({t} -> {t_prev})")
    assert_matches(r.f["z_step_out"][-1], r.f["z0"], "final latent is the last update")


# ---------------------------------------------------------------------------------------------- inversion

@pytest.fixture(scope="module")
def inversion(models, prompts):
    vae, den, _, _ = models
    f = load_file(FIXTURES / "inversion.safetensors")
    feats, masks = prompts
    B, T = f["z_T"].shape[:2]
    with torch.no_grad():
        z_source = vae.encode(f["source_motion"])[0]
    return f, z_source, feats[0:1].expand(B, -1, -1), masks[0:1].expand(B, -1), torch.ones(B, T, dtype=torch.bool)


def test_the_inversion_starts_from_the_reference_source_latent(inversion):
    f, z_source, *_ = inversion
    assert_matches(z_source, f["z_source"], "VAE mean of the source clip")


def test_every_unconditional_inversion_move_matches_the_reference(models, inversion):
    """Each move t -> t + 100 (0 -> 100, ..., 800 -> 900): the unconditional v at the reference's latent
    and the DDIM inversion step equal the reference's."""
    _, den, _, _ = models
    f, _, uncond, uncond_mask, lm = inversion
    sch = DDIMSchedule()
    assert list(zip(f["t_from"].tolist(), f["t_to"].tolist())) == sch.inversion_pairs(STEPS)[1:]
    with torch.no_grad():
        for k, (t_from, t_to) in enumerate(zip(f["t_from"].tolist(), f["t_to"].tolist())):
            z = f["z_from"][k]
            v = den(z, torch.full((z.shape[0],), t_from, dtype=torch.long), uncond, uncond_mask, lm)
            assert_matches(v, f["v"][k], f"unconditional v at t={t_from}")
            assert_matches(sch.inversion_step(z, v, t_from, t_to), f["z_to"][k], f"move {t_from} -> {t_to}")


def test_ddim_invert_by_default_reaches_the_reference_noise(models, inversion):
    """``ddim_invert`` (start "reference": the clean latent stands for t = 0) from our source latent
    reaches the reference's z_T; start "clean" (one extra move from ᾱ = 1) does not."""
    _, den, _, _ = models
    f, z, uncond, uncond_mask, lm = inversion
    sch = DDIMSchedule()
    z_T, traj = ddim_invert(den, sch, z, lm, uncond, uncond_mask, STEPS, return_trajectory=True)
    for k in range(len(f["z_to"])):
        assert_matches(traj[k + 1], f["z_to"][k], f"inversion level {k + 1}")
    assert_matches(z_T, f["z_T"], "inverted noise z_T")
    assert relative_error(ddim_invert(den, sch, z, lm, uncond, uncond_mask, STEPS, start="clean"), f["z_T"]) > TOL
