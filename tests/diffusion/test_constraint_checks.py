"""Constraint inputs and losses at their edges: the refusals name what they found, a row is active when
either kind of constraint touches it, one constrained frame is its own mean, and the decoder's output
shape is checked in both dimensions."""
from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.constraints import (ConstraintGuide, MotionConstraints, constraint_losses,
                                                  decode_latents)
from hyperlora_core.motion import features_to_joints_torch

MEAN = np.zeros(263, dtype=np.float32)
STD = np.full(263, 0.1, dtype=np.float32)


def test_root_xz_of_the_wrong_shape_is_refused_with_the_shape_found():
    with pytest.raises(ValueError, match=r"^MotionConstraints\.root_xz: expected \[B, T, 2\], found \(2, 5, 3\)$"):
        MotionConstraints(root_xz=torch.zeros(2, 5, 3))


def test_a_root_mask_that_does_not_fit_root_xz_is_refused_with_both_shapes():
    with pytest.raises(ValueError, match=r"^MotionConstraints\.root_mask: expected \(2, 5\), found \(2, 4\)$"):
        MotionConstraints(root_xz=torch.zeros(2, 5, 2), root_mask=torch.ones(2, 4, dtype=torch.bool))


def test_keyframes_of_the_wrong_shape_are_refused_with_the_shape_found():
    with pytest.raises(ValueError, match=r"^MotionConstraints\.keyframes: expected \[B, T, 22, 3\], "
                                         r"found \(2, 5, 21, 3\)$"):
        MotionConstraints(keyframes=torch.zeros(2, 5, 21, 3), keyframe_mask=torch.ones(2, 5, dtype=torch.bool))


def test_a_keyframe_mask_that_does_not_fit_is_refused_naming_both_accepted_shapes():
    with pytest.raises(ValueError, match=r"^MotionConstraints\.keyframe_mask: expected \(2, 5\) or \(2, 5, 22\), "
                                         r"found \(2, 4, 22\)$"):
        MotionConstraints(keyframes=torch.zeros(2, 5, 22, 3), keyframe_mask=torch.ones(2, 4, dtype=torch.bool))


def test_a_row_is_active_when_only_its_keyframes_or_only_its_root_are_constrained():
    root_mask = torch.tensor([[True, False], [False, False], [False, False]])
    key_mask = torch.tensor([[False, False], [False, True], [False, False]])
    c = MotionConstraints(root_xz=torch.zeros(3, 2, 2), root_mask=root_mask,
                          keyframes=torch.zeros(3, 2, 22, 3), keyframe_mask=key_mask)
    assert c.active_rows().tolist() == [True, True, False]


def test_one_constrained_root_frame_scores_its_own_squared_error():
    g = torch.Generator().manual_seed(3)
    joints = features_to_joints_torch(torch.randn(1, 6, 263, generator=g) * 0.05, torch.tensor([6]))
    target = joints[:, :, 0, [0, 2]].clone()
    target[0, 2] += torch.tensor([0.3, 0.4])  # 0.25 m² off at frame 2
    mask = torch.zeros(1, 6, dtype=torch.bool)
    mask[0, 2] = True
    loss = constraint_losses(joints, torch.tensor([6]), MotionConstraints(root_xz=target, root_mask=mask))["root"]
    assert loss.item() == pytest.approx(0.25, rel=1e-5)
    one_joint = torch.zeros(1, 6, 22, dtype=torch.bool)
    one_joint[0, 4, 7] = True
    keys = joints.clone()
    keys[0, 4, 7] += torch.tensor([0.0, 0.6, 0.8])  # 1 m² off, one joint of one frame
    loss = constraint_losses(joints, torch.tensor([6]), MotionConstraints(keyframes=keys, keyframe_mask=one_joint))
    assert loss["keyframe"].item() == pytest.approx(1.0, rel=1e-5)


class _WrongShapeVAE:
    """A decoder that breaks its contract in one dimension (no real VAE here can, which is the point)."""

    def __init__(self, frames_per_latent: int, feature_dim: int):
        self.frames_per_latent, self.feature_dim = frames_per_latent, feature_dim

    def decode(self, z):
        return torch.zeros(z.shape[0], self.frames_per_latent * z.shape[1], self.feature_dim)


@pytest.mark.parametrize("per_latent, dim, found", [(3, 263, "(1, 6, 263)"), (4, 262, "(1, 8, 262)")])
def test_a_decoder_output_wrong_in_either_dimension_is_refused_with_its_shape(per_latent, dim, found):
    z = torch.zeros(1, 2, 7, 8)
    with pytest.raises(RuntimeError, match=rf"^vae\.decode: expected \[n, 8, 263\], found {re.escape(found)}$"):
        decode_latents(_WrongShapeVAE(per_latent, dim), z, torch.tensor([2]))


def test_the_guide_zeroes_the_joints_past_each_clips_length(tiny):
    guide = ConstraintGuide(tiny.vae, MEAN + 0.5, STD)  # a non-zero mean: padding would decode to a real pose
    z = torch.randn(2, 4, tiny.J, tiny.D, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        joints = guide.joints(z, torch.tensor([4, 2]))
    assert joints.shape == (2, 16, 22, 3)
    assert bool((joints[1, 8:] == 0).all())
    assert bool(joints[1, :8].abs().sum(-1).gt(0).all())
