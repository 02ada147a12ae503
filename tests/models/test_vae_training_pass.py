"""The ST-VAE's training pass: the reparameterised draw, what forward samples by default, the layers its config
asks for, and latent statistics taken in any float dtype."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.models.config import VAEConfig
from hyperlora_core.models.vae import STVAE, latent_mask_from_frames


def _vae(**cfg) -> STVAE:
    torch.manual_seed(0)
    return STVAE(VAEConfig(**{"latent_dim": 8, "n_extra_layers": 0, **cfg})).eval()


def test_the_draw_is_mean_plus_seeded_noise_times_the_standard_deviation():
    mean = torch.randn(2, 3, 7, 8, dtype=torch.float64)
    logvar = torch.randn(2, 3, 7, 8, dtype=torch.float64)
    z = STVAE.reparameterize(mean, logvar, torch.Generator().manual_seed(5))
    eps = torch.randn(mean.shape, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    assert z.dtype == torch.float64
    torch.testing.assert_close(z, mean + eps * torch.exp(0.5 * logvar), rtol=0, atol=0)
    again = STVAE.reparameterize(mean, logvar, torch.Generator().manual_seed(5))
    assert torch.equal(z, again)


def test_forward_decodes_a_draw_by_default_and_the_mean_when_asked_under_the_given_mask():
    vae = _vae()
    x = torch.randn(2, 16, 263)
    mask = torch.ones(2, 16, dtype=torch.bool)
    mask[1, 8:] = False
    with torch.no_grad():
        mean, logvar = vae.encode(x, mask)
        rec, m, lv = vae(x, mask, generator=torch.Generator().manual_seed(3))
        torch.testing.assert_close(m, mean, rtol=0, atol=0)
        torch.testing.assert_close(lv, logvar, rtol=0, atol=0)
        drawn = STVAE.reparameterize(mean, logvar, torch.Generator().manual_seed(3))
        torch.testing.assert_close(rec, vae.decode(drawn), rtol=0, atol=0)
        at_mean, _, _ = vae(x, mask, sample=False)
        torch.testing.assert_close(at_mean, vae.decode(mean), rtol=0, atol=0)
    assert not torch.equal(rec, at_mean)


@pytest.mark.parametrize("norm", ["none", "layer"])
def test_every_residual_block_has_the_configured_norm_activation_and_dropout(norm):
    vae = _vae(norm=norm, activation="silu", dropout=0.25)
    blocks = [b for part in (vae.conv_enc, vae.conv_dec) for seq in part.layers for b in seq
              if type(b).__name__ == "ResSTConv"]
    assert len(blocks) == 4
    for block in blocks:
        kinds = [type(m).__name__ for m in block.modules()]
        assert kinds.count("LayerNorm") == (2 if norm == "layer" else 0)
        assert "SiLU" in kinds and "GELU" not in kinds
        assert {m.p for m in block.modules() if isinstance(m, torch.nn.Dropout)} == {0.25}
    relu = _vae(activation="relu")
    assert any(isinstance(m, torch.nn.ReLU) for m in relu.modules())


def test_latent_statistics_are_stored_in_float32_from_any_float_input():
    vae = _vae()
    g = torch.Generator().manual_seed(1)
    mean = torch.randn(7, 8, generator=g, dtype=torch.float64)
    std = torch.rand(7, 8, generator=g, dtype=torch.float64) + 0.5
    vae.set_latent_stats(mean, std)
    assert vae.latent_mean.dtype == vae.latent_std.dtype == torch.float32
    torch.testing.assert_close(vae.latent_mean, mean.float(), rtol=0, atol=0)
    torch.testing.assert_close(vae.latent_std, std.float(), rtol=0, atol=0)
    bad = std.clone()
    bad[0, 0] = float("nan")
    with pytest.raises(ValueError, match=r"^STVAE.set_latent_stats: latent_std must be a finite \[7, 8\] tensor, "
                                         r"found \[7, 8\] with NaN/inf$"):
        vae.set_latent_stats(mean, bad)
    with pytest.raises(ValueError, match=r"^STVAE.set_latent_stats: latent_std must be a finite \[7, 8\] tensor, "
                                         r"found \[7, 9\]$"):
        vae.set_latent_stats(mean, torch.ones(7, 9))


def test_a_frame_mask_of_another_length_than_four_frames_a_step_is_refused_by_message():
    with pytest.raises(ValueError, match=r"^frame count must be a multiple of 4, got 10$"):
        latent_mask_from_frames(torch.ones(2, 10, dtype=torch.bool))


def test_the_graph_mean_is_over_self_and_neighbours_with_unit_weights_and_both_linears_carry_a_bias():
    from hyperlora_core.models.skeleton_conv import GraphConv, adjacency

    assert adjacency([(0, 1), (1, 2)], 3).tolist() == [[1.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]]
    conv = GraphConv(3, 4)
    assert conv.linear1.bias is not None and conv.linear2.bias is not None
    bare = GraphConv(3, 4, bias=False)
    assert bare.linear1.bias is None and bare.linear2.bias is None
    x = torch.randn(2, 3, 3)
    adj = adjacency([(0, 1), (1, 2)], 3)
    want = bare.linear1(x) + adj @ bare.linear2(x) / (adj.sum(-1, keepdim=True) + 1e-6)
    torch.testing.assert_close(bare(x, adj), want, rtol=0, atol=0)


def test_unpooling_gives_each_fine_joint_the_sum_of_its_coarse_groups_and_convolutions_need_an_odd_kernel():
    from hyperlora_core.models.skeleton_conv import LEVEL_EDGES, POOL_GROUPS, STConv, STUnpool

    for depth in (0, 1):
        w = STUnpool(depth).skeleton_unpool
        for k, members in enumerate(POOL_GROUPS[depth]):
            assert w[list(members), k].tolist() == [1.0] * len(members)
        assert int((w != 0).sum()) == sum(len(m) for m in POOL_GROUPS[depth])  # nothing else, no normalisation
    with pytest.raises(ValueError, match=r"^STConv kernel_size must be odd, got 4$"):
        STConv(LEVEL_EDGES[0], 22, 8, 8, 4)
