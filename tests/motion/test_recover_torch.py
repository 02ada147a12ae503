"""The torch recover_from_ric is the numpy one, batched, masked by length and differentiable."""
from __future__ import annotations

import numpy as np
import torch

from hyperlora_core.motion import features_to_joints, features_to_joints_torch, joints_to_features


def test_batched_torch_recovery_matches_numpy(synthetic_joints):
    feats = np.stack([joints_to_features(synthetic_joints(s, frames=61)) for s in range(3)])
    ours = features_to_joints_torch(torch.from_numpy(feats).double()).numpy()
    np.testing.assert_allclose(ours, features_to_joints(feats), atol=1e-5)


def test_padding_is_masked_and_never_changes_earlier_frames(synthetic_joints):
    short = joints_to_features(synthetic_joints(1, frames=41))  # 40 feature frames
    padded = np.zeros((2, 60, 263), dtype=np.float32)
    padded[0, :40] = short
    padded[1] = joints_to_features(synthetic_joints(2, frames=61))
    padded[0, 40:] = 123.0  # garbage in the padding
    out = features_to_joints_torch(torch.from_numpy(padded), lengths=torch.tensor([40, 60]))
    np.testing.assert_allclose(out[0, :40].numpy(), features_to_joints(short), atol=1e-5)
    assert torch.all(out[0, 40:] == 0)


def test_gradients_reach_every_feature_that_positions_depend_on(synthetic_joints):
    feats = torch.from_numpy(joints_to_features(synthetic_joints(3, frames=41))).double().requires_grad_()
    features_to_joints_torch(feats[None]).pow(2).sum().backward()
    grad = feats.grad.abs().sum(0)
    assert (grad[:67] > 0).all()  # root channels and ric
    assert (grad[67:] == 0).all()  # rotations, velocities, contacts are not used by recovery


def test_an_unbatched_clip_recovers_as_row_0_of_a_batch(synthetic_joints):
    feats = torch.from_numpy(joints_to_features(synthetic_joints(5, 24)).astype(np.float32))
    one = features_to_joints_torch(feats)
    assert one.shape == (feats.shape[0], 22, 3)
    torch.testing.assert_close(one, features_to_joints_torch(feats[None])[0])


def test_a_frame_that_is_not_263_wide_is_refused_naming_the_shape():
    import pytest

    with pytest.raises(ValueError, match=r"^features: expected last dim 263, found \(2, 8, 262\)$"):
        features_to_joints_torch(torch.zeros(2, 8, 262))
