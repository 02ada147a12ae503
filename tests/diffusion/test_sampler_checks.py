"""The reverse process at its edges: what each guidance records, a single constrained row, constraints that touch
no row, a step of size 0, the trajectory's last entry, and every refusal by its message."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.constraints import ConstraintGuide, MotionConstraints
from hyperlora_core.diffusion.sampler import StylizedSampler, initial_noise, lengths_to_mask

from .conftest import random_styles, random_text, uncond_text

MEAN = np.zeros(263, dtype=np.float32)
STD = np.full(263, 0.1, dtype=np.float32)
LENGTHS = [4, 4, 3]


def _sampler(tiny, guide=True, encoder=True, **cfg):
    return StylizedSampler(tiny.denoiser, tiny.style_encoder if encoder else None, tiny.hyperlora,
                           cfg=SamplerConfig(**{"steps": 4, **cfg}),
                           constraint_guide=ConstraintGuide(tiny.vae, MEAN, STD) if guide else None)


def _run(sampler, tiny, **kw):
    tok, mask = random_text(3, 5)
    ut, um = uncond_text()
    z = initial_noise([7, 8, 9], LENGTHS, tiny.J, tiny.D)
    return sampler.sample(z, lengths_to_mask(torch.tensor(LENGTHS)), tok, mask, ut, um, **kw)


def _root_only(rows: list[bool]) -> MotionConstraints:
    mask = torch.zeros(3, 16, dtype=torch.bool)
    for b, on in enumerate(rows):
        mask[b, :4] = on
    return MotionConstraints(root_xz=torch.full((3, 16, 2), 0.5), root_mask=mask)


def test_one_constrained_row_is_guided_and_the_others_record_nan(tiny):
    out = _run(_sampler(tiny), tiny, constraints=_root_only([False, True, False]))
    assert [k for k, _ in out.constraint_losses] == [0, 1, 2, 3]
    for _, loss in out.constraint_losses:
        assert bool(torch.isnan(loss[[0, 2]]).all()) and bool(torch.isfinite(loss[1]))
    free = _run(_sampler(tiny), tiny)
    assert not torch.allclose(out.z0[1], free.z0[1]) and torch.allclose(out.z0[0], free.z0[0], atol=1e-6)


def test_constraints_that_touch_no_row_and_a_constraint_step_of_0_leave_the_sample_alone(tiny):
    free = _run(_sampler(tiny), tiny)
    none_active = _run(_sampler(tiny), tiny, constraints=_root_only([False, False, False]))
    zero_step = _run(_sampler(tiny, constraint_lambda=0.0), tiny, constraints=_root_only([True, True, True]))
    for out in (none_active, zero_step):
        assert out.constraint_losses == [] and torch.equal(out.z0, free.z0)


def test_foot_guidance_records_every_steps_index_and_every_rows_loss(tiny):
    out = _run(_sampler(tiny, foot_lambda=0.5), tiny)
    assert [k for k, _ in out.foot_losses] == [0, 1, 2, 3]
    for _, loss in out.foot_losses:
        assert loss.shape == (3,) and bool(torch.isfinite(loss).all())


def test_the_guidance_window_limits_style_and_constraint_guidance_but_not_the_feet(tiny):
    styles = random_styles(3, tiny.S, 5)
    out = _run(_sampler(tiny, foot_lambda=0.5, guidance_end=0.5), tiny, style=styles,
               constraints=_root_only([True, True, True]))
    assert [k for k, _ in out.style_losses] == [0, 1]
    assert [k for k, _ in out.constraint_losses] == [0, 1]
    assert [k for k, _ in out.foot_losses] == [0, 1, 2, 3]


def test_the_trajectory_holds_the_latent_entering_each_step_then_z0(tiny):
    out = _run(_sampler(tiny, style_guidance=False), tiny, return_trajectory=True)
    assert len(out.trajectory) == 5 and torch.equal(out.trajectory[-1], out.z0)
    z = initial_noise([7, 8, 9], LENGTHS, tiny.J, tiny.D) * lengths_to_mask(torch.tensor(LENGTHS))[:, :, None, None]
    assert torch.equal(out.trajectory[0], z)


@pytest.mark.parametrize("kwargs, message", [
    (dict(encoder=False), r"^StylizedSampler: style guidance needs a style_encoder$"),
    (dict(guide=False, guidance_space="motion"),
     r"^StylizedSampler: style guidance in motion space needs a constraint_guide \(the VAE\)$"),
    (dict(guide=False, foot_lambda=1.0),
     r"^StylizedSampler: foot-contact guidance needs a constraint_guide \(VAE \+ mean/std\)$"),
])
def test_each_missing_part_of_the_guidance_is_named(tiny, kwargs, message):
    with pytest.raises(ValueError, match=message):
        _run(_sampler(tiny, **kwargs), tiny, style=random_styles(3, tiny.S, 1))


def test_style_guidance_without_embeddings_and_an_uncond_mask_of_the_wrong_rows_are_named(tiny):
    sampler = _sampler(tiny)
    film = sampler.film_tables(random_styles(3, tiny.S, 2))
    with pytest.raises(ValueError, match=r"^StylizedSampler: style guidance needs the reference style embeddings "
                                         r"\(style=\)$"):
        _run(sampler, tiny, film=film, has_style=torch.ones(3, dtype=torch.bool))
    tok, mask = random_text(3, 5)
    ut, um = uncond_text()
    z = initial_noise([7, 8, 9], LENGTHS, tiny.J, tiny.D)
    with pytest.raises(ValueError, match=r"^StylizedSampler: uncond_mask has 2 rows, expected 1 or 3$"):
        sampler.sample(z, lengths_to_mask(torch.tensor(LENGTHS)), tok, mask, ut.expand(3, -1, -1),
                       um.expand(2, -1))
