"""DDIMSchedule's edges: which settings and timesteps it accepts, what it says when it refuses, and the
dtype and spacing of what it returns (the mutation run of docs/testing.md found these unpinned)."""
from __future__ import annotations

import re

import pytest
import torch

from hyperlora_core.diffusion.schedule import DDIMSchedule
from hyperlora_core.models.config import DiffusionConfig


def _refused(message: str):
    return pytest.raises(ValueError, match="^" + re.escape(message) + "$")


def test_two_train_steps_are_the_fewest_accepted():
    assert DDIMSchedule(num_train_steps=2).alphas_cumprod.shape == (2,)
    with _refused("DDIMSchedule: expected num_train_steps >= 2, found 1"):
        DDIMSchedule(num_train_steps=1)


@pytest.mark.parametrize("start, end", [(0.0, 0.012), (0.00085, 1.0), (0.00085, 1.5), (0.02, 0.01)])
def test_betas_outside_zero_to_one_or_decreasing_are_refused(start, end):
    with _refused(f"DDIMSchedule: expected 0 < beta_start <= beta_end < 1, found {start}, {end}"):
        DDIMSchedule(beta_start=start, beta_end=end)


def test_equal_beta_endpoints_give_constant_betas():
    sch = DDIMSchedule(num_train_steps=10, beta_start=0.01, beta_end=0.01)
    assert torch.allclose(sch.betas, torch.full((10,), 0.01, dtype=torch.float64), atol=1e-15)


def test_from_config_keeps_both_beta_endpoints_and_defaults_to_no_offset():
    cfg = DiffusionConfig(num_train_steps=500, beta_start=0.001, beta_end=0.02)
    got = DDIMSchedule.from_config(cfg)
    want = DDIMSchedule(500, 0.001, 0.02)
    assert (got.beta_start, got.beta_end, got.steps_offset) == (0.001, 0.02, 0)
    assert torch.equal(got.alphas_cumprod, want.alphas_cumprod)
    assert DDIMSchedule.from_config(cfg, steps_offset=3).steps_offset == 3


def test_as_many_sampler_steps_as_train_steps_visit_every_level():
    sch = DDIMSchedule(num_train_steps=8)
    assert sch.timesteps(8).tolist() == [7, 6, 5, 4, 3, 2, 1, 0]
    with _refused("DDIMSchedule.timesteps: expected 1 <= n <= 8, found 9"):
        sch.timesteps(9)
    with _refused("DDIMSchedule.timesteps: expected 1 <= n <= 8, found 0"):
        sch.timesteps(0)


def test_an_offset_that_reaches_the_train_step_count_is_refused():
    # n = N with offset 1 would start at t = N, one past the last trained level
    with _refused("DDIMSchedule.timesteps: offset 1 pushes the first timestep past 7 for n=8"):
        DDIMSchedule(num_train_steps=8, steps_offset=1).timesteps(8)
    assert DDIMSchedule(num_train_steps=8, steps_offset=1).timesteps(4).tolist() == [7, 5, 3, 1]


def test_prev_timesteps_step_down_by_the_integer_ratio():
    prev = DDIMSchedule().prev_timesteps(3)  # ratio 1000 // 3 = 333, not 333.3
    assert prev.dtype == torch.long and prev.tolist() == [333, 0, -333]


def test_a_timestep_at_or_past_the_train_step_count_is_refused_by_name():
    sch = DDIMSchedule(num_train_steps=10)
    assert float(sch.alpha_bar(9)) == float(sch.alphas_cumprod[9])
    with _refused("DDIMSchedule: timestep out of range: 10 (max 9)"):
        sch.alpha_bar(10)
    with _refused("DDIMSchedule: timestep out of range: [3, 12] (max 9)"):
        sch.alpha_bar(torch.tensor([3, 12]))


def test_per_row_timesteps_must_match_the_batch_and_be_one_dimensional():
    sch = DDIMSchedule()
    x = torch.zeros(3, 2)
    with _refused("DDIMSchedule: 2 timesteps for a batch of 3"):
        sch.add_noise(x, x, torch.tensor([1, 2]))
    with _refused("DDIMSchedule: timesteps must be a scalar or 1-D, found shape (3, 1)"):
        sch.add_noise(x, x, torch.tensor([[1], [2], [3]]))


def test_per_row_coefficients_take_the_samples_dtype():
    """float64 coefficients on one t per row would promote a float32 batch to float64; they are cast first."""
    sch = DDIMSchedule()
    g = torch.Generator().manual_seed(1)
    x0, eps = torch.randn(3, 4, generator=g), torch.randn(3, 4, generator=g)
    t = torch.tensor([10, 500, 990])
    for out in (sch.add_noise(x0, eps, t), sch.v_target(x0, eps, t), sch.predict_x0(x0, eps, t),
                sch.predict_eps(x0, eps, t), sch.move(x0, eps, t, t - 5)):
        assert out.dtype == torch.float32
    a = sch.alpha_bar(t).sqrt().float()[:, None]
    s = (1 - sch.alpha_bar(t)).sqrt().float()[:, None]
    assert torch.equal(sch.add_noise(x0, eps, t), a * x0 + s * eps)
