"""Denoiser: shapes, SALAD key names, FiLM tables that drive each row, masks that isolate padding."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.models.config import DenoiserConfig
from hyperlora_core.models.denoiser import Denoiser

CFG = DenoiserConfig(latent_dim=8, width=32, n_heads=4, ff_dim=64, text_dim=24)


def make(seed: int = 0, cfg: DenoiserConfig = CFG) -> Denoiser:
    torch.manual_seed(seed)
    return Denoiser(cfg).eval()


def inputs(b: int = 3, t: int = 6, length: int = 5, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(b, t, 7, 8, generator=g)
    steps = torch.randint(0, 1000, (b,), generator=g)
    text = torch.randn(b, length, 24, generator=g)
    return z, steps, text, torch.ones(b, length, dtype=torch.bool), torch.ones(b, t, dtype=torch.bool)


def test_output_shape_and_film_count():
    den = make()
    z, t, text, tmask, lmask = inputs()
    assert den(z, t, text, tmask, lmask).shape == z.shape
    assert den.num_films == 20 and len(den.film_linears()) == 20
    assert den.base_film(t).shape == (3, 20, 64)
    assert den.time_embedding(t).shape == (3, 32)


def test_film_order_is_documented():
    names = make().film_names()
    assert names[:5] == ["transformer.input_blocks.0.temp_film", "transformer.input_blocks.0.skel_film",
                         "transformer.input_blocks.0.cross_film", "transformer.input_blocks.0.ffn_film",
                         "transformer.input_blocks.1.temp_film"]
    assert names[8] == "transformer.middle_block.temp_film" and names[-1] == "transformer.output_blocks.1.ffn_film"
    den = make()
    modules = dict(den.named_modules())
    assert [modules[n].proj for n in names] == den.film_linears()


def test_base_film_is_each_generators_linear_of_silu_et():
    den = make()
    t = torch.tensor([0, 500, 999])
    phi = den.film_inputs(den.time_embedding(t))
    torch.testing.assert_close(phi, torch.nn.functional.silu(den.time_embedding(t)))
    expected = torch.stack([lin(phi) for lin in den.film_linears()], dim=1)
    torch.testing.assert_close(den.base_film(t), expected)
    # each generator run as the module it is (SALAD's DenseFiLM: SiLU then Linear) gives its row of the table
    e_t = den.time_embedding(t)
    by_module = torch.stack([film(e_t) for film in den._films], dim=1)
    torch.testing.assert_close(den.base_film(t), by_module)


def test_passing_the_base_film_equals_passing_timesteps():
    den = make()
    z, t, text, tmask, lmask = inputs()
    torch.testing.assert_close(den(z, t, text, tmask, lmask, film=den.base_film(t)), den(z, t, text, tmask, lmask))
    # a film table makes the timesteps redundant
    torch.testing.assert_close(den(z, None, text, tmask, lmask, film=den.base_film(t)), den(z, t, text, tmask, lmask))


def test_one_timestep_broadcasts_over_the_batch():
    den = make()
    z, _, text, tmask, lmask = inputs()
    one = den(z, torch.tensor([7]), text, tmask, lmask)
    torch.testing.assert_close(one, den(z, torch.full((3,), 7), text, tmask, lmask))


def test_each_row_follows_its_own_film_row():
    """Rows styled differently in one batch equal the same rows run on their own."""
    den = make()
    z, t, text, tmask, lmask = inputs(b=2)
    base = den.base_film(t)
    g = torch.Generator().manual_seed(5)
    film = base + 0.3 * torch.randn(base.shape, generator=g)  # two different "styles"
    both = den(z, t, text, tmask, lmask, film=film)
    for b in range(2):
        alone = den(z[b:b + 1], t[b:b + 1], text[b:b + 1], tmask[b:b + 1], lmask[b:b + 1], film=film[b:b + 1])
        torch.testing.assert_close(both[b:b + 1], alone, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(both, den(z, t, text, tmask, lmask), atol=1e-3)  # the film matters


@pytest.mark.parametrize("rope", [False, True])
def test_padded_latent_frames_do_not_change_real_frames(rope):
    den = make(cfg=CFG.replace(temporal_rope=rope))
    z, t, text, tmask, _ = inputs(b=2, t=5)
    ref = den(z, t, text, tmask, torch.ones(2, 5, dtype=torch.bool))  # no padding at all
    garbage = torch.randn(2, 3, 7, 8) * 100
    garbage[0, 1, 2, 3] = float("nan")
    padded = torch.cat([z, garbage], dim=1)
    lmask = torch.zeros(2, 8, dtype=torch.bool)
    lmask[:, :5] = True
    out = den(padded, t, text, tmask, lmask)
    torch.testing.assert_close(out[:, :5], ref, rtol=1e-5, atol=1e-5)


def test_padded_text_tokens_do_not_change_the_output():
    den = make()
    z, t, text, _, lmask = inputs(b=2, length=4)
    ref = den(z, t, text, torch.ones(2, 4, dtype=torch.bool), lmask)
    padded = torch.cat([text, torch.randn(2, 6, 24) * 100], dim=1)
    tmask = torch.zeros(2, 10, dtype=torch.bool)
    tmask[:, :4] = True
    torch.testing.assert_close(den(z, t, padded, tmask, lmask), ref, rtol=1e-5, atol=1e-5)


def test_shape_errors_are_clear():
    den = make()
    z, t, text, tmask, lmask = inputs()
    with pytest.raises(ValueError, match="film"):
        den(z, t, text, tmask, lmask, film=torch.zeros(3, 19, 64))
    with pytest.raises(ValueError, match="text"):
        den(z, t, text[..., :10], tmask, lmask)


def test_state_dict_uses_salads_key_names():
    sd = make().state_dict()
    for key, shape in {
        "input_process.layers.0.weight": (32, 8),
        "output_process.layers.3.weight": (8, 32),
        "word_emb.weight": (32, 24),
        "transformer.input_blocks.0.skel_film.linear.1.weight": (64, 32),
        "transformer.middle_block.temp_attn.Wq.weight": (32, 32),
        "transformer.output_blocks.1.cross_src_norm.weight": (32,),
        "transformer.output_blocks.1.cross_tgt_norm.bias": (32,),
        "transformer.input_blocks.1.ffn_linear1.weight": (64, 32),
        "transformer.skip_blocks.1.weight": (32, 64),
    }.items():
        assert tuple(sd[key].shape) == shape, key
    assert not any(k.startswith("clip_model.") for k in sd)


def test_timestep_embedding_is_salads_cosine_first_sinusoid_into_a_256_wide_mlp():
    """SALAD's TimestepEmbedding: keys timestep_emb.mlp.{0,2}, input 256 = [cos(t f_i), sin(t f_i)],
    f_i = 10000^(-i/128); a real checkpoint's (W, 256) first weight must load."""
    den = make()
    keys = {k: tuple(v.shape) for k, v in den.state_dict().items() if k.startswith("timestep_emb.")}
    assert keys == {"timestep_emb.mlp.0.weight": (32, 256), "timestep_emb.mlp.0.bias": (32,),
                    "timestep_emb.mlp.2.weight": (32, 32), "timestep_emb.mlp.2.bias": (32,)}
    t = torch.tensor([0, 7, 999])
    i = torch.arange(128, dtype=torch.float64)
    f = 10000.0 ** (-i / 128)
    arg = t.double()[:, None] * f
    expected_in = torch.cat([arg.cos(), arg.sin()], dim=1).float()
    mlp = den.timestep_emb.mlp
    expected = mlp[2](torch.nn.functional.silu(mlp[0](expected_in)))
    torch.testing.assert_close(den.time_embedding(t), expected, atol=1e-5, rtol=1e-5)


def test_rotary_scores_depend_only_on_the_frame_offset_and_keep_lengths():
    from hyperlora_core.models.attention import ROPE_BASE, _rotate, rotary_tables

    cos, sin = rotary_tables(9, 6)
    assert cos.shape == (9, 3)
    assert torch.allclose(torch.atan2(sin[1], cos[1]), torch.tensor([1.0, ROPE_BASE ** (-2 / 6), ROPE_BASE ** (-4 / 6)]))
    g = torch.Generator().manual_seed(0)
    q, k = torch.randn(6, generator=g), torch.randn(6, generator=g)
    qs, ks = _rotate(q.expand(1, 1, 9, 6), cos, sin), _rotate(k.expand(1, 1, 9, 6), cos, sin)
    assert torch.allclose(qs.norm(dim=-1), q.norm().expand(1, 1, 9), atol=1e-6)  # a rotation
    scores = (qs[0, 0] @ ks[0, 0].T)  # [9, 9]: the same vectors at every position
    for offset in range(-8, 9):
        diag = torch.diagonal(scores, offset)
        assert torch.allclose(diag, diag[0].expand_as(diag), atol=1e-5)  # Toeplitz: a function of i - j
    assert not torch.allclose(torch.diagonal(scores, 1)[0], torch.diagonal(scores, 2)[0], atol=1e-3)


def test_temporal_rope_changes_only_the_temporal_scores_not_the_keys_and_is_written_only_when_on():
    from hyperlora_core.errors import InputError

    rope_cfg = CFG.replace(temporal_rope=True)
    torch.manual_seed(0)
    plain = Denoiser(CFG).eval()
    rope = Denoiser(rope_cfg).eval()
    assert list(rope.state_dict()) == list(plain.state_dict())  # parameter-free: a SALAD checkpoint loads into either
    rope.load_state_dict(plain.state_dict())
    g = torch.Generator().manual_seed(1)
    z, text = torch.randn(2, 6, 7, 8, generator=g), torch.randn(2, 3, 24, generator=g)
    tmask = torch.ones(2, 3, dtype=torch.bool)
    t = torch.tensor([10, 700])
    with torch.no_grad():
        a, b = plain(z, t, text, tmask), rope(z, t, text, tmask)
        one_frame = z[:, :1]
        # one frame: every offset is 0, nothing rotates relative to anything
        assert torch.allclose(plain(one_frame, t, text, tmask), rope(one_frame, t, text, tmask), atol=1e-5)
    assert not torch.allclose(a, b, atol=1e-3)
    assert "temporal_rope" not in CFG.to_dict() and rope_cfg.to_dict()["temporal_rope"] is True
    assert DenoiserConfig.from_dict(rope_cfg.to_dict()) == rope_cfg
    with pytest.raises(InputError, match="temporal_rope.*an even head width"):
        DenoiserConfig(latent_dim=8, width=36, n_heads=4, ff_dim=64, text_dim=24, temporal_rope=True)
