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


def test_constraints_need_a_target_and_keyframes_need_their_mask():
    with pytest.raises(ValueError, match=r"^MotionConstraints: give root_xz, keyframes or both$"):
        MotionConstraints()
    with pytest.raises(ValueError, match=r"^MotionConstraints\.keyframe_mask: required with keyframes$"):
        MotionConstraints(keyframes=torch.zeros(1, 3, 22, 3))


def test_root_and_keyframe_targets_must_agree_on_the_batch_not_on_the_frames():
    with pytest.raises(ValueError, match=r"^MotionConstraints: root_xz and keyframes disagree on the batch size: "
                                         r"\[2, 3\]$"):
        MotionConstraints(root_xz=torch.zeros(2, 4, 2), keyframes=torch.zeros(3, 4, 22, 3),
                          keyframe_mask=torch.ones(3, 4, dtype=torch.bool))
    c = MotionConstraints(root_xz=torch.zeros(2, 4, 2), keyframes=torch.zeros(2, 6, 22, 3),
                          keyframe_mask=torch.ones(2, 6, dtype=torch.bool))
    assert c.batch_size == 2


def test_selecting_rows_keeps_their_root_masks():
    mask = torch.tensor([[True, False, False], [False, True, True]])
    c = MotionConstraints(root_xz=torch.arange(12.0).reshape(2, 3, 2), root_mask=mask)
    picked = c.select(torch.tensor([1]))
    assert picked.root_mask.tolist() == [[False, True, True]]
    assert torch.equal(picked.root_xz, c.root_xz[1:])


def test_the_frame_at_a_clips_length_is_past_its_end():
    g = torch.Generator().manual_seed(4)
    joints = features_to_joints_torch(torch.randn(1, 6, 263, generator=g) * 0.05, torch.tensor([6]))
    target = joints[:, :, 0, [0, 2]].clone()
    target[0, 4] += torch.tensor([3.0, 4.0])  # 25 m² off at frame 4, the first frame past a 4-frame clip
    loss = constraint_losses(joints, torch.tensor([4]), MotionConstraints(root_xz=target))
    assert loss["root"].item() == pytest.approx(0.0, abs=1e-10)


def test_the_guide_denormalises_with_the_mean_added_and_weighs_both_losses_once_by_default(tiny):
    mean = np.linspace(-0.2, 0.3, 263).astype(np.float32)
    guide = ConstraintGuide(tiny.vae, mean, STD)
    z = torch.randn(1, 3, tiny.J, tiny.D, generator=torch.Generator().manual_seed(1))
    lengths = torch.tensor([3])
    with torch.no_grad():
        expected = features_to_joints_torch(decode_latents(tiny.vae, z, lengths) * torch.from_numpy(STD)
                                            + torch.from_numpy(mean), lengths * 4)
        joints = guide.joints(z, lengths)
    assert torch.allclose(joints, expected, atol=1e-6)
    assert (guide.root_weight, guide.keyframe_weight) == (1.0, 1.0)
    c = MotionConstraints(root_xz=joints[:, :, 0, [0, 2]] + 0.1, keyframes=joints + 0.2,
                          keyframe_mask=torch.ones(1, 12, dtype=torch.bool))
    with torch.no_grad():
        parts = guide.losses(z, lengths, c)
        assert guide.loss(z, lengths, c).item() == pytest.approx((parts["root"] + parts["keyframe"]).item())


def test_the_guides_losses_count_every_feature_frame_of_the_clip(tiny):
    guide = ConstraintGuide(tiny.vae, MEAN, STD)
    z = torch.randn(1, 3, tiny.J, tiny.D, generator=torch.Generator().manual_seed(2))
    lengths = torch.tensor([3])
    with torch.no_grad():
        target = guide.joints(z, lengths)[:, :, 0, [0, 2]].clone()
        target[0, 11] += torch.tensor([1.2, 1.6])  # 4 m² off at the clip's last feature frame, of 12
        loss = guide.losses(z, lengths, MotionConstraints(root_xz=target))["root"]
    assert loss.item() == pytest.approx(4.0 / 12, rel=1e-4)


@pytest.mark.parametrize("mean, std, found", [(np.zeros(262), np.ones(263), "(262,) / (263,)"),
                                              (np.zeros(263), np.ones(264), "(263,) / (264,)")])
def test_the_guide_names_the_shapes_of_a_wrong_mean_or_std(tiny, mean, std, found):
    with pytest.raises(ValueError, match=rf"^ConstraintGuide: mean/std must be \(263,\), found {re.escape(found)}$"):
        ConstraintGuide(tiny.vae, mean, std)
