"""Our DDIM schedule and reverse pass equal diffusers' DDIMScheduler as the reference configures it."""
from __future__ import annotations

import diffusers  # a test dependency (pip install -e '.[test]'): missing means a broken install
import pytest
import torch

from hyperlora_core.diffusion.schedule import DDIMSchedule


def reference_scheduler(**extra):
    # the reference's construction: library defaults apart from these (clip_sample=False)
    return diffusers.DDIMScheduler(num_train_timesteps=1000, beta_start=0.00085, beta_end=0.012,
                                   beta_schedule="scaled_linear", prediction_type="v_prediction",
                                   clip_sample=False, **extra)


@pytest.mark.parametrize("steps", [50, 20, 10])
def test_default_timesteps_equal_diffusers(steps):
    ref = reference_scheduler()
    ref.set_timesteps(steps)
    assert DDIMSchedule().timesteps(steps).tolist() == ref.timesteps.tolist()
    torch.testing.assert_close(DDIMSchedule().alphas_cumprod, ref.alphas_cumprod.double(), atol=1e-7, rtol=1e-6)


@pytest.mark.parametrize("zero_snr", [False, True])
def test_a_full_reverse_pass_equals_diffusers(zero_snr):
    """Same fixed 'network' (a smooth function of z and t), 10 steps, float64: every intermediate equal."""
    extra = {"rescale_betas_zero_snr": True} if zero_snr else {}
    ref = reference_scheduler(**extra)
    ref.set_timesteps(10)
    ours = DDIMSchedule(zero_terminal_snr=zero_snr)

    def net(z: torch.Tensor, t: int) -> torch.Tensor:
        return torch.tanh(0.7 * z + 0.001 * t) - 0.3 * z

    g = torch.Generator().manual_seed(0)
    z_ref = torch.randn(2, 12, 7, 4, generator=g, dtype=torch.float64)
    z_ours = z_ref.clone()
    for t, t_prev in ours.step_pairs(10):
        z_ref = ref.step(net(z_ref, t), t, z_ref).prev_sample
        z_ours = ours.step(z_ours, net(z_ours, t), t, t_prev)
        torch.testing.assert_close(z_ours, z_ref, atol=1e-5, rtol=1e-5)
