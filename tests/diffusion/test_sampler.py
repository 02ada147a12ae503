"""StylizedSampler on tiny real models: batching, determinism, CFG fallback, guidance, precompute."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.guidance import cfg_combine, normalized_step
from hyperlora_core.diffusion.sampler import StylizedSampler, initial_noise, lengths_to_mask

from .conftest import plain_text_cfg, random_styles, random_text, run_tiny, sample_inputs, tiny_sampler, uncond_text

ATOL = 2e-4  # "equal to float tolerance": different batch sizes may round matmuls differently


class _Counter:
    def __init__(self):
        self.calls, self.rows = 0, []

    def __call__(self, module, args, kwargs=None):
        self.calls += 1
        self.rows.append(args[0].shape[0])


def test_initial_noise_depends_only_on_seed_and_length():
    a = initial_noise([5, 6], [3, 5], 7, 4)
    b = initial_noise([6], [5], 7, 4)
    assert a.shape == (2, 5, 7, 4) and bool((a[0, 3:] == 0).all())
    assert torch.equal(a[1], b[0])
    assert torch.equal(a[0, :3], torch.randn((3, 7, 4), generator=torch.Generator().manual_seed(5)))


def test_one_batched_forward_of_3b_rows_per_step(tiny, monkeypatch):
    sampler = tiny_sampler(tiny, steps=3)
    tok, mask = random_text(4, 1)
    styles = random_styles(4, tiny.S, 1)
    hook = _Counter()
    base_rows = []
    real_base_film = tiny.denoiser.base_film

    def counting_base_film(t):
        base_rows.append(t.shape[0])
        return real_base_film(t)

    monkeypatch.setattr(tiny.denoiser, "base_film", counting_base_film)
    h = tiny.denoiser.register_forward_pre_hook(hook)
    try:
        run_tiny(sampler, tiny, [6, 6, 5, 3], [1, 2, 3, 4], tok, mask, style=styles)
        assert hook.calls == 3 and hook.rows == [12, 12, 12]  # 3B rows, once per step
        assert base_rows == [1, 1, 1]  # the base FiLM: once per step, for one timestep, shared by 2B rows
        hook.calls, hook.rows = 0, []
        run_tiny(sampler, tiny, [6, 6, 5, 3], [1, 2, 3, 4], tok, mask, style=styles,
             has_style=torch.tensor([True, False, True, False]))
        assert hook.calls == 3 and hook.rows == [10, 10, 10]  # 2B + the 2 styled rows
    finally:
        h.remove()


def test_hypernetwork_never_runs_inside_the_step_loop(tiny):
    hl = tiny.hyperlora
    calls = {"n": 0}

    def count(module, args):
        calls["n"] += 1

    hooks = [mod.register_forward_pre_hook(count) for mod in hl.modules()]
    try:
        tok, mask = random_text(2, 2)
        styles = random_styles(2, tiny.S, 2)
        sampler = tiny_sampler(tiny, steps=2)
        sampler.film_tables(styles)
        per_table = calls["n"]
        assert per_table > 0
        counts = []
        for steps in (2, 6):
            calls["n"] = 0
            run_tiny(tiny_sampler(tiny, steps=steps), tiny, [5, 4], [1, 2], tok, mask, style=styles)
            counts.append(calls["n"])
        assert counts == [per_table, per_table]  # one table computation, independent of the step count
        tables = tiny_sampler(tiny, steps=6).film_tables(styles)
        calls["n"] = 0
        run_tiny(tiny_sampler(tiny, steps=6), tiny, [5, 4], [1, 2], tok, mask, style=styles, film=tables)
        assert calls["n"] == 0  # precomputed tables: the hypernetwork does not run at all
    finally:
        for h in hooks:
            h.remove()


def test_film_tables_shape_and_stylized_rows_differ(tiny):
    sampler = tiny_sampler(tiny, steps=5)
    tables = sampler.film_tables(random_styles(3, tiny.S, 3))
    F, W = tiny.denoiser.num_films, tiny.denoiser.width
    assert tables.shape == (3, 5, F, 2 * W)
    base = tiny.denoiser.base_film(sampler.timesteps)
    assert not torch.allclose(tables[0], base)  # randomised B: the style really changes FiLM


def test_mixed_style_batch_equals_one_style_at_a_time(tiny):
    sampler = tiny_sampler(tiny)
    lengths, seeds = [6, 5, 6, 4, 3], [10, 11, 12, 13, 14]
    tok, mask = random_text(5, 4)
    pool = random_styles(2, tiny.S, 4)
    pick = [0, 1, 0, 1, 0]
    styles = pool[pick]
    mixed = run_tiny(sampler, tiny, lengths, seeds, tok, mask, style=styles).z0
    for k in (0, 1):
        rows = [b for b in range(5) if pick[b] == k]
        ls = [lengths[b] for b in rows]
        one = run_tiny(sampler, tiny, ls, [seeds[b] for b in rows], tok[rows], mask[rows], style=styles[rows]).z0
        for j, b in enumerate(rows):
            n = lengths[b]
            assert torch.allclose(mixed[b, :n], one[j, :n], atol=ATOL), (k, b, (mixed[b, :n] - one[j, :n]).abs().max())


def test_same_seed_same_clip_regardless_of_batch(tiny):
    sampler = tiny_sampler(tiny)
    tok, mask = random_text(3, 5)
    styles = random_styles(3, tiny.S, 5)
    lengths, seeds = [6, 4, 5], [7, 8, 9]
    full = run_tiny(sampler, tiny, lengths, seeds, tok, mask, style=styles).z0
    again = run_tiny(sampler, tiny, lengths, seeds, tok, mask, style=styles).z0
    assert torch.equal(full, again)  # identical batching: byte-identical
    order = [2, 0]
    sub = run_tiny(sampler, tiny, [lengths[i] for i in order], [seeds[i] for i in order], tok[order], mask[order],
               style=styles[order]).z0
    alone = run_tiny(sampler, tiny, [lengths[0]], [seeds[0]], tok[:1], mask[:1], style=styles[:1]).z0
    n = lengths[0]
    assert torch.allclose(full[0, :n], sub[1, :n], atol=ATOL)
    assert torch.allclose(full[0, :n], alone[0, :n], atol=ATOL)
    assert torch.allclose(full[2, :5], sub[0, :5], atol=ATOL)
    # a different seed gives a different clip
    other = run_tiny(sampler, tiny, [n], [seeds[0] + 1], tok[:1], mask[:1], style=styles[:1]).z0
    assert not torch.allclose(other[0], alone[0], atol=1e-2)
    # padded frames are exactly zero
    assert bool((full[1, 4:] == 0).all()) and bool((full[2, 5:] == 0).all())


def test_rows_without_style_are_plain_text_cfg(tiny):
    sampler = tiny_sampler(tiny)
    lengths, seeds = [6, 5, 4], [21, 22, 23]
    tok, mask = random_text(3, 6)
    styles = random_styles(3, tiny.S, 6)
    has = torch.tensor([True, False, True])
    mixed = run_tiny(sampler, tiny, lengths, seeds, tok, mask, style=styles, has_style=has).z0
    plain = run_tiny(sampler, tiny, lengths, seeds, tok, mask).z0  # no style anywhere
    z, lm, _, _ = sample_inputs(tiny, lengths, seeds)
    ref = plain_text_cfg(tiny, 4, z, lm, tok, mask, 7.5)
    assert torch.allclose(mixed[1], plain[1], atol=ATOL)
    assert torch.allclose(plain, ref, atol=ATOL)
    assert not torch.allclose(mixed[0], plain[0], atol=1e-3)  # the styled rows did change


def test_a_sample_predicting_denoiser_is_sampled_as_the_x0_it_outputs(tiny):
    """Under a "sample" schedule every network output is x0̂: the text-CFG reverse process written with x0̂
    mixing and an ε̂ derived from it (no v anywhere) gives the sampler's z0."""
    from hyperlora_core.diffusion.schedule import DDIMSchedule

    sch = DDIMSchedule(zero_terminal_snr=True, prediction_type="sample")
    sampler = StylizedSampler(tiny.denoiser, cfg=SamplerConfig(steps=4, w_text=2.5), schedule=sch)
    lengths, seeds = [6, 4], [41, 42]
    tok, mask = random_text(2, 8)
    got = run_tiny(sampler, tiny, lengths, seeds, tok, mask).z0
    z, lm, _, _ = sample_inputs(tiny, lengths, seeds)
    ut, um = uncond_text()
    frame = lm[:, :, None, None].float()
    z = z * frame
    with torch.no_grad():
        for t, tp in sch.step_pairs(4):
            tt = torch.full((2,), t)
            x_u = tiny.denoiser(z, tt, ut.expand(2, -1, -1), um.expand(2, -1), lm)
            x_t = tiny.denoiser(z, tt, tok, mask, lm)
            x0 = x_u + 2.5 * (x_t - x_u)
            ab, ab_prev = float(sch.alpha_bar(t)), float(sch.alpha_bar(tp))
            eps = (z - ab ** 0.5 * x0) / (1 - ab) ** 0.5
            z = (ab_prev ** 0.5 * x0 + (1 - ab_prev) ** 0.5 * eps) * frame
    assert torch.allclose(got, z, atol=ATOL)
    as_v = StylizedSampler(tiny.denoiser, cfg=SamplerConfig(steps=4, w_text=2.5),
                           schedule=DDIMSchedule(zero_terminal_snr=True))
    assert not torch.allclose(run_tiny(as_v, tiny, lengths, seeds, tok, mask).z0, got, atol=1e-2)


def test_starting_at_step_k_runs_exactly_the_rest_of_the_reverse_process(tiny):
    """SDEdit: the full run's latent entering step k, sampled from k, ends where the full run ends; style rows too."""
    sampler = tiny_sampler(tiny, steps=5)
    lengths, seeds = [6, 4], [51, 52]
    tok, mask = random_text(2, 9)
    styles = random_styles(2, tiny.S, 9)
    ut, um = uncond_text()
    lm = lengths_to_mask(torch.tensor(lengths))
    full = run_tiny(sampler, tiny, lengths, seeds, tok, mask, style=styles, return_trajectory=True)
    for k in (1, 4):
        part = sampler.sample(full.trajectory[k], lm, tok, mask, ut, um, style=styles, start_step=k,
                              return_trajectory=True)
        assert torch.allclose(part.z0, full.z0, atol=1e-5)
        assert len(part.trajectory) == 5 - k + 1
        assert [k_ for k_, _ in part.style_losses] == list(range(k, 5))  # guided from step k on, step indices kept
    for bad in (5, -1, True, 1.0):
        with pytest.raises(ValueError, match=rf"start_step must be an int in \[0, 5\), found {bad!r}"):
            sampler.sample(full.trajectory[0], lm, tok, mask, ut, um, start_step=bad)


def test_style_guidance_lowers_style_loss(tiny):
    lengths, seeds = [8, 8, 6, 7], [31, 32, 33, 34]
    tok, mask = random_text(4, 7)
    styles = random_styles(4, tiny.S, 7)

    def final_loss(guided: bool, **extra):
        sampler = tiny_sampler(tiny, steps=10, style_guidance=guided, **extra)
        out = run_tiny(sampler, tiny, lengths, seeds, tok, mask, style=styles)
        lm = lengths_to_mask(torch.tensor(lengths))
        with torch.no_grad():
            s_hat = tiny.style_encoder(out.z0, lm)
        return (s_hat - styles).pow(2).sum(-1), out

    off, out_off = final_loss(False)
    on, out_on = final_loss(True)
    assert out_off.style_losses == [] and len(out_on.style_losses) == 10
    assert bool((on < off).all()), (on, off)
    # a window over the second half only guides steps 5..9
    _, half = final_loss(True, guidance_start=0.5)
    assert [k for k, _ in half.style_losses] == [5, 6, 7, 8, 9]
    # a step of size 0 is no guidance: nothing is scored and the clips are the unguided ones
    zero, out_zero = final_loss(True, guidance_lambda=0.0)
    assert out_zero.style_losses == [] and torch.equal(out_zero.z0, out_off.z0)


def test_style_guidance_needs_embeddings_and_encoder(tiny):
    sampler = StylizedSampler(tiny.denoiser, None, tiny.hyperlora, cfg=SamplerConfig(steps=2))
    tok, mask = random_text(1, 8)
    with pytest.raises(ValueError, match="style_encoder"):
        run_tiny(sampler, tiny, [4], [1], tok, mask, style=random_styles(1, tiny.S, 8))
    tables = sampler.film_tables(random_styles(1, tiny.S, 8))
    with pytest.raises(ValueError, match="style embeddings"):
        run_tiny(tiny_sampler(tiny, steps=2), tiny, [4], [1], tok, mask, film=tables)
    # guidance off: tables alone are enough
    out = run_tiny(tiny_sampler(tiny, steps=2, style_guidance=False), tiny, [4], [1], tok, mask, film=tables)
    assert out.z0.shape == (1, 4, tiny.J, tiny.D)


def test_normalized_step_is_per_sample_and_ignores_padding():
    g = torch.zeros(2, 3, 7, 2)
    g[0] = 3.0
    g[1, :2] = -1.0
    g[1, 2] = 1e6  # padding: must not enter the norm or get a step
    lm = torch.tensor([[True, True, True], [True, True, False]])
    step = normalized_step(g, lm, 0.75, 1e-8)
    assert step[0].norm().item() == pytest.approx(0.75, rel=1e-6)
    assert step[1].norm().item() == pytest.approx(0.75, rel=1e-6)
    assert bool((step[1, 2] == 0).all())
    assert torch.equal(cfg_combine(torch.zeros(1), torch.ones(1), 7.5), torch.tensor([7.5]))


def _one_guided_step_by_hand(m, z, lm, tok, mask, style, t, t_prev, w_text, w_style, lam, rule):
    """One reverse step written out against the modules (no sampler or guidance code): 3-way CFG v at z,
    ẑ0 = α z − σ v (v fixed), the style loss of the chosen rule, its gradient, the move, then DDIM."""
    from hyperlora_core.diffusion.schedule import DDIMSchedule

    sch = DDIMSchedule()
    ut, um = uncond_text()
    B = z.shape[0]
    tt = torch.full((B,), t)
    with torch.no_grad():
        film = m.hyperlora.film_table(style, m.denoiser, torch.tensor([t]))[:, 0]
        v_u = m.denoiser(z, tt, ut.expand(B, -1, -1), um.expand(B, -1), lm)
        v_t = m.denoiser(z, tt, tok, mask, lm)
        v_ts = m.denoiser(z, tt, tok, mask, lm, film=film)
        v = (v_u + w_text * (v_t - v_u) + w_style * (v_ts - v_t)) * lm[:, :, None, None]
    zg = z.clone().requires_grad_(True)
    ab = sch.alpha_bar(t).float()
    z0_hat = ab.sqrt() * zg - (1 - ab).sqrt() * v
    if rule == "paper":
        loss = (m.style_encoder(z0_hat, lm) - style).pow(2).sum()
    else:  # the reference's: unnormalised token sum over real frames, mean squared error
        raw = m.style_encoder.pooled(z0_hat, lm) * z.shape[2]
        loss = (raw - style).pow(2).mean(-1).sum()
    (g,) = torch.autograd.grad(loss, zg)
    norm = g.flatten(1).norm(dim=1).view(-1, 1, 1, 1)
    move = lam * g / (norm + 1e-8) if rule == "paper" else g / norm.clamp_min(1e-6)
    return sch.step(z - move, v, t, t_prev) * lm[:, :, None, None]


@pytest.mark.parametrize("rule", ["paper", "reference"])
def test_a_guided_step_is_the_documented_arithmetic(tiny, rule):
    """steps=1 (t 0 -> clean): the sampler's output equals the step written out by hand, for both rules,
    with the paper's λ, per-sample norms and full-length rows."""
    lengths, seeds = [6, 6], [41, 42]
    z, lm, tok, mask = sample_inputs(tiny, lengths, seeds, text_seed=3)
    style = random_styles(2, tiny.S, 9)
    cfg = dict(steps=1, w_text=2.0, w_style=1.5, guidance_lambda=0.75, guidance_rule=rule)
    out = run_tiny(tiny_sampler(tiny, **cfg), tiny, lengths, seeds, tok, mask, style=style)
    by_hand = _one_guided_step_by_hand(tiny, z, lm, tok, mask, style, 0, -1, 2.0, 1.5, 0.75, rule)
    unguided = run_tiny(tiny_sampler(tiny, **{**cfg, "style_guidance": False}), tiny, lengths, seeds, tok, mask, style=style)
    assert torch.allclose(out.z0, by_hand, atol=1e-5), (out.z0 - by_hand).abs().max()
    assert not torch.allclose(out.z0, unguided.z0, atol=1e-3)  # the move is not negligible here


def _refusal_cases():
    """(what to change in a valid 2-row call, the start of the message it must raise)."""
    return [
        ("mask", "StylizedSampler: latent_mask (2, 3) does not match z_T (2, 4, "),
        ("has_style", "StylizedSampler: has_style must be [2], found (3,)"),
        ("style_rows", "StylizedSampler: style has 1 rows, expected 2"),
        ("film_steps", "StylizedSampler: film must be [B=2, K=2, F, 2W], found (2, 3, "),
        ("film_rows", "StylizedSampler: film must be [B=2, K=2, F, 2W], found (1, 2, "),
        ("neither", "StylizedSampler: rows have a style but neither style embeddings nor FiLM tables"),
        ("text_rows", "StylizedSampler: text has 3 rows, expected 2"),
        ("uncond_rows", "StylizedSampler: uncond_text has 2 rows, expected 1 or 3"),
        ("constraint_rows", "StylizedSampler: constraints are for 3 rows, expected 2"),
        ("constraints", "StylizedSampler: constraints need a constraint_guide (VAE + mean/std)"),
    ]


@pytest.mark.parametrize(("case", "message"), _refusal_cases())
def test_each_inconsistent_input_is_refused_with_what_was_expected_and_found(tiny, case, message):
    from hyperlora_core.diffusion.constraints import MotionConstraints

    sampler = tiny_sampler(tiny, steps=2, style_guidance=False)
    lengths = [4, 3]
    z = initial_noise([1, 2], lengths, tiny.J, tiny.D)
    lm = lengths_to_mask(torch.tensor(lengths))
    tok, mask = random_text(2, 3)
    ut, um = uncond_text()
    style = random_styles(2, tiny.S, 4)
    kw: dict = {"style": style}
    if case == "mask":
        lm = lm[:, :3]
    elif case == "has_style":
        kw["has_style"] = torch.tensor([True, False, True])
    elif case == "style_rows":
        kw["style"] = style[:1]
    elif case in ("film_steps", "film_rows"):
        tables = tiny_sampler(tiny, steps=3 if case == "film_steps" else 2).film_tables(style)
        kw = {"film": tables if case == "film_steps" else tables[:1]}
    elif case == "neither":
        kw = {"has_style": torch.tensor([True, False])}
    elif case == "text_rows":
        tok, mask = random_text(3, 3)
    elif case == "uncond_rows":
        ut, um = random_text(2, 5)
        z, lm = initial_noise([1, 2, 3], [4, 3, 2], tiny.J, tiny.D), lengths_to_mask(torch.tensor([4, 3, 2]))
        tok, mask = random_text(3, 3)
        kw = {}
    elif case in ("constraint_rows", "constraints"):
        kw["constraints"] = MotionConstraints(root_xz=torch.zeros(3 if case == "constraint_rows" else 2, 16, 2))
    with pytest.raises(ValueError) as err:
        sampler.sample(z, lm, tok, mask, ut, um, **kw)
    assert str(err.value).startswith(message), str(err.value)
