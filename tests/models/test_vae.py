"""ST-VAE: the SALAD joint split of the 263-d frame, latent shapes, exact layout reassembly, masks."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.models.config import VAEConfig
from hyperlora_core.models.skeleton_conv import LEVEL_JOINTS, POOL_GROUPS, STPool, STUnpool
from hyperlora_core.models.vae import (
    STVAE,
    joint_feature_indices,
    latent_mask_from_frames,
    merge_joint_features,
    split_joint_features,
)

CFG = VAEConfig(latent_dim=8, n_extra_layers=0)


def make_vae(cfg: VAEConfig = CFG, seed: int = 0) -> STVAE:
    torch.manual_seed(seed)
    return STVAE(cfg).eval()


def test_joint_split_is_salads():
    idx = joint_feature_indices()
    assert len(idx) == 22
    assert sorted(i for j in idx for i in j) == list(range(263))  # every feature exactly once
    assert idx[0] == [0, 1, 2, 3, 193, 194, 195]  # root: rot vel, lin vel x z, height, its local velocity
    # joint 5: ric 4+3*4.., rot6d 67+6*4.., local velocity 193+3*5..
    assert idx[5] == [16, 17, 18, 91, 92, 93, 94, 95, 96, 208, 209, 210]
    dims = [len(j) for j in idx]
    assert dims[0] == 7 and all(dims[j] == 13 for j in (7, 10, 8, 11))
    assert sum(d == 12 for d in dims) == 17
    # the contact bit comes last, in the layout's order 7, 10, 8, 11
    assert [idx[j][-1] for j in (7, 10, 8, 11)] == [259, 260, 261, 262]


def test_split_then_merge_is_the_identity():
    x = torch.randn(2, 8, 263)
    idx = joint_feature_indices()
    assert torch.equal(merge_joint_features(split_joint_features(x, idx), idx), x)


def test_pooling_tables():
    assert LEVEL_JOINTS == (22, 12, 7)
    for depth in (0, 1):
        assert sorted({j for g in POOL_GROUPS[depth] for j in g}) == list(range(LEVEL_JOINTS[depth]))
        w = STPool(depth).skeleton_pool
        assert w.shape == (LEVEL_JOINTS[depth + 1], LEVEL_JOINTS[depth])
        assert torch.allclose(w.sum(dim=1), torch.ones(w.shape[0]))
        assert STUnpool(depth).skeleton_unpool.shape == (LEVEL_JOINTS[depth], LEVEL_JOINTS[depth + 1])


@pytest.mark.parametrize("frames", [4, 40, 196])
def test_encode_decode_shapes(frames):
    vae = make_vae()
    x = torch.randn(3, frames, 263)
    mean, logvar = vae.encode(x)
    assert mean.shape == logvar.shape == (3, frames // 4, 7, 8)
    assert vae.decode(mean).shape == (3, frames, 263)
    recon, m2, _ = vae(x, sample=False)
    assert recon.shape == x.shape and torch.equal(m2, mean)


def test_frame_count_must_be_a_multiple_of_four():
    with pytest.raises(ValueError, match="multiple of 4"):
        make_vae().encode(torch.randn(1, 42, 263))


def test_decoder_heads_reassemble_the_exact_263_layout():
    """With every head's output fixed to its joint's feature positions, the decoded frame must read
    0, 1, ..., 262: each head's value lands exactly where the encoder took it from."""
    vae = make_vae()
    with torch.no_grad():
        for j, head in enumerate(vae.motion_dec.layers):
            head[2].weight.zero_()
            head[2].bias.copy_(torch.tensor(joint_feature_indices()[j], dtype=torch.float32))
    out = vae.decode(torch.randn(2, 3, 7, 8))
    assert torch.equal(out, torch.arange(263.0).expand(2, 12, 263))


def test_padding_does_not_change_the_real_latent_frames():
    vae = make_vae(VAEConfig(latent_dim=8, n_extra_layers=1))
    clip = torch.randn(1, 64, 263)
    ref_mean, ref_logvar = vae.encode(clip)  # the clip alone, no padding

    garbage = torch.randn(2, 32, 263) * 50
    garbage[1, 5] = float("nan")  # not even NaN padding may leak
    padded = torch.cat([clip.expand(2, -1, -1), garbage], dim=1)
    mask = torch.zeros(2, 96, dtype=torch.bool)
    mask[:, :64] = True
    mean, logvar = vae.encode(padded, mask)
    torch.testing.assert_close(mean[:, :16], ref_mean.expand(2, -1, -1, -1), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(logvar[:, :16], ref_logvar.expand(2, -1, -1, -1), rtol=1e-5, atol=1e-5)
    assert torch.count_nonzero(mean[:, 16:]) == 0 and torch.count_nonzero(logvar[:, 16:]) == 0


def test_latent_mask_from_frames():
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[0, :8] = True
    mask[1, :9] = True
    assert latent_mask_from_frames(mask).tolist() == [[True, True, False], [True, True, True]]


def test_state_dict_uses_salads_key_names():
    sd = make_vae().state_dict()
    for key, shape in {
        "motion_enc.layers.0.0.weight": (8, 7),
        "motion_enc.layers.7.0.weight": (8, 13),
        "motion_dec.layers.21.2.weight": (12, 8),
        "conv_enc.layers.0.0.layers.2.graph_conv.linear1.weight": (8, 8),
        "conv_enc.layers.0.0.layers.5.temp_conv.weight": (8, 8, 3),
        "conv_enc.layers.0.0.layers.2.adj_matrix": (22, 22),
        "conv_enc.layers.0.1.skeleton_pool": (12, 22),
        "conv_enc.layers.1.1.skeleton_pool": (7, 12),
        "conv_dec.layers.0.0.skeleton_unpool": (12, 7),
        "conv_dec.layers.1.1.layers.2.adj_matrix": (22, 22),
        "dist.weight": (7, 8, 16),
        "dist.bias": (7, 16),
    }.items():
        assert tuple(sd[key].shape) == shape, key


def _stats(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(7, CFG.latent_dim, generator=g), torch.rand(7, CFG.latent_dim, generator=g) + 0.5


def test_standardised_latents_are_the_raw_ones_shifted_and_scaled_and_decode_to_the_same_motion():
    raw, std_vae = make_vae(), make_vae()
    mean, std = _stats()
    std_vae.set_latent_stats(mean, std)
    assert not raw.standardises_latents and std_vae.standardises_latents
    x = torch.randn(2, 16, 263)
    with torch.no_grad():
        z_raw, lv_raw = raw.encode(x)
        z, lv = std_vae.encode(x)
        torch.testing.assert_close(z, (z_raw - mean) / std)
        torch.testing.assert_close(lv, lv_raw - 2 * torch.log(std))  # the same distribution, rescaled
        torch.testing.assert_close(std_vae.decode(z), raw.decode(z_raw), atol=1e-5, rtol=1e-5)
    # not in the state dict: SALAD's keys stay exactly SALAD's
    assert "latent_mean" not in std_vae.state_dict() and "latent_std" not in std_vae.state_dict()


def test_padding_stays_zero_after_standardisation():
    vae = make_vae()
    vae.set_latent_stats(*_stats())
    x, mask = torch.randn(1, 16, 263), torch.zeros(1, 16, dtype=torch.bool)
    mask[0, :8] = True
    with torch.no_grad():
        z, lv = vae.encode(x, mask)
    assert bool((z[0, 2:] == 0).all()) and bool((lv[0, 2:] == 0).all()) and bool((z[0, :2] != 0).any())


@pytest.mark.parametrize(("mean", "std", "message"), [
    (torch.zeros(7, 4), torch.ones(7, 4), r"latent_mean must be a finite \[7, 8\] tensor, found \[7, 4\]"),
    (torch.zeros(7, 8), torch.ones(7, 8).index_fill(1, torch.tensor([3]), 0.0), "latent_std must be > 0, found min 0"),
    (torch.full((7, 8), float("nan")), torch.ones(7, 8), "latent_mean must be a finite .* with NaN/inf"),
])
def test_unusable_latent_statistics_are_refused_and_leave_the_vae_as_it_was(mean, std, message):
    vae = make_vae()
    with pytest.raises(ValueError, match=message):
        vae.set_latent_stats(mean, std)
    assert not vae.standardises_latents
