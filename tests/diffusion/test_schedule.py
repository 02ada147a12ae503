"""Schedule math: betas, ᾱ, the x0/ε/v identities, and DDIM steps/inversion against analytic oracles.

The two "models" here are analytic predictors, not networks, and exist only to test the schedule
algebra: each returns the exact v a perfect denoiser would return for its data distribution.
"""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.schedule import DDIMSchedule


class KnownX0Oracle:
    """Analytic stand-in for a perfect denoiser whose data is the single point ``x0``.

    For z at level t it returns the exact v: ε(z) = (z − α_t x0)/σ_t, v = α_t ε − σ_t x0. Used only
    for schedule-math tests (a DDIM step with this v must land exactly on the noised x0).
    """

    def __init__(self, schedule: DDIMSchedule, x0: torch.Tensor):
        self.sch, self.x0 = schedule, x0

    def __call__(self, z: torch.Tensor, t: int) -> torch.Tensor:
        ab = float(self.sch.alpha_bar(t))
        a, s = ab ** 0.5, (1 - ab) ** 0.5
        eps = (z - a * self.x0) / s
        return a * eps - s * self.x0


class GaussianOracle:
    """Analytic stand-in for a perfect denoiser of Gaussian data x0 ~ N(mu, std² I).

    Returns v from the exact posterior means E[x0|z_t], E[ε|z_t]. Its probability-flow ODE is a smooth
    invertible map, so DDIM inversion then reverse sampling must reconstruct x0 up to a discretisation
    error that vanishes with more steps. Used only for schedule-math tests.
    """

    def __init__(self, schedule: DDIMSchedule, mu: torch.Tensor, std: float):
        self.sch, self.mu, self.std = schedule, mu, std

    def __call__(self, z: torch.Tensor, t: int) -> torch.Tensor:
        ab = float(self.sch.alpha_bar(t))
        a, s = ab ** 0.5, (1 - ab) ** 0.5
        var = self.std ** 2
        x0 = self.mu + (a * var / (a * a * var + s * s)) * (z - a * self.mu)
        eps = (z - a * x0) / s
        return a * eps - s * x0


def _invert(sch: DDIMSchedule, oracle, x0: torch.Tensor, n: int, record: list | None = None) -> torch.Tensor:
    z = x0
    for t_prev, t in sch.inversion_pairs(n):
        v = oracle(z, sch.model_timestep(t_prev))
        z = sch.inversion_step(z, v, t_prev, t)
        if record is not None:
            record.append((t, z.clone()))
    return z


def _reverse(sch: DDIMSchedule, oracle, z: torch.Tensor, n: int, record: list | None = None) -> torch.Tensor:
    for t, t_prev in sch.step_pairs(n):
        if record is not None:
            record.append((t, z.clone()))
        z = sch.step(z, oracle(z, t), t, t_prev)
    return z


def test_betas_endpoints_and_alphas_cumprod():
    sch = DDIMSchedule()
    assert sch.betas.shape == (1000,)
    assert float(sch.betas[0]) == pytest.approx(0.00085, rel=1e-12)
    assert float(sch.betas[-1]) == pytest.approx(0.012, rel=1e-12)
    # scaled-linear: linear in sqrt-space
    root = sch.betas.sqrt()
    assert torch.allclose(root[1:] - root[:-1], (root[1] - root[0]).expand(999), rtol=1e-9, atol=1e-15)
    ab = sch.alphas_cumprod
    assert bool((ab[1:] < ab[:-1]).all()) and 0 < float(ab[-1]) < float(ab[0]) < 1
    assert float(ab[0]) == pytest.approx(1 - 0.00085)
    assert torch.allclose(ab, torch.cumprod(1 - sch.betas, 0))
    # the well-known value of this schedule at the last train step
    assert float(ab[-1]) == pytest.approx(0.0047, abs=2e-4)


def test_timesteps_default_to_the_references_leading_spacing_without_offset():
    # the reference builds diffusers' DDIMScheduler with library defaults: steps_offset 0
    ts = DDIMSchedule().timesteps(50)
    assert ts[0] == 980 and ts[-1] == 0
    assert DDIMSchedule().timesteps(1).tolist() == [0]


def test_timesteps_leading_spacing_with_offset():
    sch = DDIMSchedule(steps_offset=1)
    ts = sch.timesteps(50)
    assert ts.dtype == torch.long and ts.shape == (50,)
    assert ts[0] == 981 and ts[-1] == 1
    assert bool(((ts[:-1] - ts[1:]) == 20).all())
    prev = sch.prev_timesteps(50)
    assert prev[-1] == -19 and bool((prev[:-1] == ts[1:]).all())
    assert float(sch.alpha_bar(-19)) == 1.0
    assert DDIMSchedule(steps_offset=0).timesteps(50)[-1] == 0
    assert sch.timesteps(1).tolist() == [1]
    assert sch.inversion_pairs(3) == [(t_prev, t) for t, t_prev in reversed(sch.step_pairs(3))]
    with pytest.raises(ValueError):
        sch.timesteps(0)


def test_identities_scalar_and_per_row_t():
    sch = DDIMSchedule()
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(4, 6, 7, 8, generator=g, dtype=torch.float64)
    eps = torch.randn(4, 6, 7, 8, generator=g, dtype=torch.float64)
    for t in (0, 1, 500, 999, torch.tensor([0, 10, 500, 999])):
        z = sch.add_noise(x0, eps, t)
        v = sch.v_target(x0, eps, t)
        assert torch.allclose(sch.predict_x0(z, v, t), x0, atol=1e-10)
        assert torch.allclose(sch.predict_eps(z, v, t), eps, atol=1e-10)
    # float32 samples get float32 coefficients
    z32 = sch.add_noise(x0.float(), eps.float(), 500)
    assert z32.dtype == torch.float32


def test_ddim_step_with_exact_v_lands_on_noised_x0():
    sch = DDIMSchedule()
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(3, 5, 7, 4, generator=g, dtype=torch.float64)
    eps = torch.randn(3, 5, 7, 4, generator=g, dtype=torch.float64)
    for t, t_prev in sch.step_pairs(50):
        z_t = sch.add_noise(x0, eps, t)
        z_prev = sch.step(z_t, sch.v_target(x0, eps, t), t, t_prev)
        expect = x0 if t_prev < 0 else sch.add_noise(x0, eps, t_prev)
        assert torch.allclose(z_prev, expect, atol=1e-10), (t, t_prev)


def test_full_reverse_with_known_x0_oracle_recovers_x0():
    sch = DDIMSchedule()
    g = torch.Generator().manual_seed(2)
    x0 = torch.randn(2, 4, 7, 8, generator=g, dtype=torch.float64)
    z_t = torch.randn(2, 4, 7, 8, generator=g, dtype=torch.float64)
    out = _reverse(sch, KnownX0Oracle(sch, x0), z_t, 10)
    assert torch.allclose(out, x0, atol=1e-9)


def test_reverse_retraces_the_inversion_trajectory_exactly():
    """With an exact predictor the reverse process visits the very latents the inversion visited."""
    sch = DDIMSchedule()
    g = torch.Generator().manual_seed(3)
    x0 = torch.randn(2, 4, 7, 8, generator=g, dtype=torch.float64)
    oracle = KnownX0Oracle(sch, x0)
    up: list = []
    z_T = _invert(sch, oracle, x0, 20, up)
    down: list = []
    out = _reverse(sch, oracle, z_T, 20, down)
    assert torch.allclose(out, x0, atol=1e-9)
    ups = dict(up)
    for t, z in down:
        assert torch.allclose(z, ups[t], atol=1e-9), t


def test_inversion_then_reverse_reconstructs_gaussian_data():
    sch = DDIMSchedule()
    g = torch.Generator().manual_seed(4)
    mu = torch.randn(1, 4, 7, 8, generator=g, dtype=torch.float64)
    oracle = GaussianOracle(sch, mu, std=0.5)
    x0 = mu + 0.5 * torch.randn(8, 4, 7, 8, generator=g, dtype=torch.float64)
    errors = []  # RMS error relative to the data's spread
    for n in (10, 50, 200):
        rec = _reverse(sch, oracle, _invert(sch, oracle, x0, n), n)
        errors.append(float((rec - x0).pow(2).mean().sqrt() / x0.std()))
    # measured: ~0.15, ~0.040, ~0.012 -- DDIM inversion is first order in the step size
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] < 0.06 and errors[2] < 0.02, errors
    assert errors[1] / errors[2] > 2.5, errors


def test_sampler_config_defaults_and_round_trip():
    cfg = SamplerConfig()
    assert (cfg.steps, cfg.w_text, cfg.w_style, cfg.style_guidance, cfg.guidance_lambda) == (50, 7.5, 1.5, True, 0.75)
    assert (cfg.guidance_start, cfg.guidance_end, cfg.eps, cfg.text_guidance_start) == (0.0, 1.0, 1e-8, 0.0)
    assert SamplerConfig.from_dict(cfg.to_dict()) == cfg
    assert all(cfg.guided_at(k) for k in range(cfg.steps))
    half = cfg.replace(steps=10, guidance_start=0.5)
    assert [half.guided_at(k) for k in range(10)] == [False] * 5 + [True] * 5
    with pytest.raises(ValueError):
        SamplerConfig(guidance_start=0.8, guidance_end=0.2)
    with pytest.raises(ValueError):
        SamplerConfig.from_dict({"stepz": 3})
    with pytest.raises(Exception):
        cfg.steps = 3  # frozen


def test_zero_terminal_snr_ends_at_pure_noise_and_keeps_the_first_level():
    plain, zt = DDIMSchedule(), DDIMSchedule(zero_terminal_snr=True)
    assert float(zt.alpha_bar(999)) == 0.0  # SALAD's schedule leaves 0.0047 of signal there
    assert float(zt.alpha_bar(0)) == pytest.approx(float(plain.alpha_bar(0)), rel=1e-12)
    ab = zt.alphas_cumprod
    assert bool((ab[1:] < ab[:-1]).all())  # still strictly decreasing
    assert torch.allclose(ab, torch.cumprod(1 - zt.betas, 0))  # betas stay consistent with ᾱ
    # sqrt(ᾱ) is an affine map of the original one (Lin et al. 2024, Alg. 1)
    a, b = plain.alphas_cumprod.sqrt(), ab.sqrt()
    ratio = (b[1:] - b[:-1]) / (a[1:] - a[:-1])
    assert torch.allclose(ratio, ratio[0].expand_as(ratio))
    # at the terminal level v-prediction reads x0 = -v, and a DDIM step from there is well defined
    x0, noise = torch.randn(2, 5), torch.randn(2, 5)
    z = zt.add_noise(x0, noise, 999)
    assert torch.allclose(z, noise)
    assert torch.allclose(zt.predict_x0(z, zt.v_target(x0, noise, 999), 999), x0)


def test_schedule_from_model_config():
    from hyperlora_core.models.config import DiffusionConfig, ModelConfig

    sch = DDIMSchedule.from_config(DiffusionConfig(zero_terminal_snr=True), steps_offset=1)
    assert sch.zero_terminal_snr and sch.steps_offset == 1 and float(sch.alpha_bar(999)) == 0.0
    assert not DDIMSchedule.from_config(ModelConfig.salad().diffusion).zero_terminal_snr
    assert ModelConfig.embedded().diffusion.zero_terminal_snr


@pytest.mark.parametrize("zero_snr", [False, True])
def test_a_sample_predicting_network_is_read_as_the_v_it_implies(zero_snr):
    """Under "sample" the network's output is x0̂; output_to_v turns it into the v whose x0 is that x0̂, at
    every network label (t = 0 .. 999, zero terminal SNR included), and the training target is x0 itself."""
    v_sch = DDIMSchedule(zero_terminal_snr=zero_snr)
    x_sch = DDIMSchedule(zero_terminal_snr=zero_snr, prediction_type="sample")
    g = torch.Generator().manual_seed(3)
    x0, noise = torch.randn(4, 6, generator=g, dtype=torch.float64), torch.randn(4, 6, generator=g, dtype=torch.float64)
    t = torch.tensor([0, 1, 500, 999])
    z = x_sch.add_noise(x0, noise, t)
    assert torch.equal(x_sch.training_target(x0, noise, t), x0)
    assert torch.equal(v_sch.training_target(x0, noise, t), v_sch.v_target(x0, noise, t))
    v = x_sch.output_to_v(z, x0, t)
    assert torch.allclose(v, v_sch.v_target(x0, noise, t), atol=1e-9)
    assert torch.allclose(x_sch.predict_x0(z, v, t), x0, atol=1e-12)
    assert torch.equal(v_sch.output_to_v(z, v, t), v)  # v_prediction: the output is v already
    guess = torch.randn(4, 6, generator=g, dtype=torch.float64)  # not the truth: still its own x0̂
    assert torch.allclose(x_sch.predict_x0(z, x_sch.output_to_v(z, guess, t), t), guess, atol=1e-12)


def test_a_perfect_sample_predictor_samples_and_inverts_like_a_perfect_v_predictor():
    """The same data point reached by DDIM from either parameterisation's perfect network."""
    sch = DDIMSchedule(zero_terminal_snr=True, prediction_type="sample")
    x0 = torch.randn(3, 5, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    v_oracle = KnownX0Oracle(DDIMSchedule(zero_terminal_snr=True), x0)
    x_oracle = lambda z, t: sch.output_to_v(z, x0, sch.model_timestep(t))  # noqa: E731
    z_T = torch.randn(3, 5, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    assert torch.allclose(_reverse(sch, x_oracle, z_T, 20), x0, atol=1e-9)
    assert torch.allclose(_invert(sch, x_oracle, x0, 20), _invert(sch, v_oracle, x0, 20), atol=1e-6)


def test_prediction_type_is_checked_and_travels_from_the_model_config():
    from hyperlora_core.models.config import DiffusionConfig

    with pytest.raises(ValueError, match="prediction_type must be one of .*found 'epsilon'"):
        DDIMSchedule(prediction_type="epsilon")
    assert DDIMSchedule().prediction_type == "v_prediction"
    sch = DDIMSchedule.from_config(DiffusionConfig(prediction_type="sample"))
    assert sch.prediction_type == "sample"
