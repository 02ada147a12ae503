"""The stylized reverse process (docs/design.md §4 "Sampling", "Why precompute pays").

Per step, ONE batched denoiser forward over the rows

    [ (uncond "", no style) × B | (text, no style) × B | (text, style) × B_s ]

where B_s counts the rows that have a style (B_s = B in a fully stylized batch, giving 3B rows).
The first 2B rows get the frozen base FiLM (``denoiser.base_film(t)``, computed once per step and
shared); the style rows get their precomputed per-step FiLM table (``HyperLoRA.film_table``,
[B, K, F, 2W], gathered at step k) through ``denoiser.forward(..., film=)``. The hypernetwork runs
once per style before the loop (or never, when the caller passes tables), so a stylized step costs
what an unstylized step costs and rows may carry different styles.

    v = v_u + w_text (v_t − v_u) + w_style (v_ts − v_t)    (rows with a style)
    v = v_u + w_text (v_t − v_u)                           (rows without: plain text CFG)

Style-encoder guidance (rows with a style, ``cfg.style_guidance``, inside the guidance window):
ẑ0 = α_t z_t − σ_t v̂ (v̂ detached), L = ‖f_θ(ẑ0) − s‖², g = ∇_{z_t} L,
z_t ← z_t − λ g/(‖g‖+ε) with the norm per sample over real frames (``cfg.guidance_rule = "reference"``:
style-salad's loss and unit-length move instead, see config.py; ``cfg.guidance_space = "motion"``: L reads
f_θ(E(D(ẑ0))), through the VAE of the constraint guide); constraint guidance (rows with
constraints) adds its own normalised step computed at the same z_t, in the same window; foot-contact
guidance (``cfg.foot_lambda``) adds its step at every step, because a planted foot must stay planted in the
clean steps whatever window the style has; then the DDIM step runs with
(z_t^guided, v̂). Padded latent frames stay exactly zero throughout and never enter a norm, the style
encoder (masked) or a decoder (``decode_latents`` decodes each length on its own).

Determinism: initial noise for row b is drawn from ``torch.Generator().manual_seed(seeds[b])`` at
the clip's own latent shape, on the CPU, then padded; every later quantity is per row. So a clip
depends only on its seed and inputs, not on its batch neighbours or position (to float tolerance:
matrix kernels may round differently for different batch sizes), and identical batches give
byte-identical outputs on the same machine.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import torch

from .config import SamplerConfig
from .constraints import ConstraintGuide, MotionConstraints
from .guidance import cfg3_combine, cfg_combine, latent_frame_mask, normalized_step, reference_unit_step, style_guidance_grad
from .schedule import DDIMSchedule


@dataclass
class SampleOutput:
    """z0: final latents [B, T', J, D] (padded frames zero).

    style_losses / constraint_losses / foot_losses: one (step index, [B] loss at that step's ẑ0 before its
    guidance move) per guided step; NaN in rows the objective does not apply to.
    trajectory: the latent entering each step (only when asked for), then z0.
    """

    z0: torch.Tensor
    style_losses: list[tuple[int, torch.Tensor]] = field(default_factory=list)
    constraint_losses: list[tuple[int, torch.Tensor]] = field(default_factory=list)
    foot_losses: list[tuple[int, torch.Tensor]] = field(default_factory=list)
    trajectory: list[torch.Tensor] | None = None


def initial_noise(seeds: Sequence[int], latent_lengths: Sequence[int], joints: int, dim: int,
                  max_len: int | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Per-sample initial noise [B, T'max, J, D] on the CPU.

    Row b is ``torch.randn((latent_lengths[b], joints, dim), generator=manual_seed(seeds[b]))`` then
    zero-padded, so it depends on nothing but that seed and that length (and never on the device).
    """
    seeds = [int(s) for s in seeds]
    lengths = [int(n) for n in latent_lengths]
    if len(seeds) != len(lengths):
        raise ValueError(f"initial_noise: {len(seeds)} seeds for {len(lengths)} lengths")
    if any(n < 1 for n in lengths):
        raise ValueError(f"initial_noise: latent lengths must be >= 1, found {lengths}")
    T = max(lengths) if max_len is None else int(max_len)
    if lengths and T < max(lengths):
        raise ValueError(f"initial_noise: max_len {T} shorter than the longest clip {max(lengths)}")
    out = torch.zeros((len(seeds), T, joints, dim), dtype=dtype)
    for b, (seed, n) in enumerate(zip(seeds, lengths)):
        g = torch.Generator().manual_seed(seed)
        out[b, :n] = torch.randn((n, joints, dim), generator=g, dtype=dtype)
    return out


def lengths_to_mask(latent_lengths: torch.Tensor, max_len: int | None = None) -> torch.Tensor:
    lengths = torch.as_tensor(latent_lengths, dtype=torch.long)
    T = int(lengths.max()) if max_len is None else int(max_len)
    return torch.arange(T, device=lengths.device)[None, :] < lengths[:, None]


def _rows(x: torch.Tensor, B: int, name: str) -> torch.Tensor:
    """Broadcast a 1-row tensor to B rows; check a B-row one."""
    if x.shape[0] == B:
        return x
    if x.shape[0] == 1:
        return x.expand((B,) + tuple(x.shape[1:]))
    raise ValueError(f"StylizedSampler: {name} has {x.shape[0]} rows, expected 1 or {B}")


def _pad_tokens(tokens: torch.Tensor, mask: torch.Tensor, L: int) -> tuple[torch.Tensor, torch.Tensor]:
    if tokens.shape[1] == L:
        return tokens, mask
    extra = L - tokens.shape[1]
    return (torch.nn.functional.pad(tokens, (0, 0, 0, extra)), torch.nn.functional.pad(mask, (0, extra)))


class StylizedSampler:
    """DDIM sampler with 3-way CFG, style-encoder guidance and constraint guidance.

    ``denoiser`` follows docs/model_interfaces.md; ``style_encoder`` (f_θ) is needed for style
    guidance, ``hyperlora`` (f_ψ) only when ``sample`` is given style embeddings without FiLM tables,
    ``constraint_guide`` only for constrained rows. All networks are used read-only.
    """

    def __init__(self, denoiser, style_encoder=None, hyperlora=None, *, cfg: SamplerConfig = SamplerConfig(),
                 schedule: DDIMSchedule | None = None, constraint_guide: ConstraintGuide | None = None):
        self.denoiser = denoiser
        self.style_encoder = style_encoder
        self.hyperlora = hyperlora
        self.cfg = cfg
        self.schedule = schedule if schedule is not None else DDIMSchedule(steps_offset=cfg.steps_offset)
        self.constraint_guide = constraint_guide
        self.timesteps = self.schedule.timesteps(cfg.steps)
        self.prev_timesteps = self.schedule.prev_timesteps(cfg.steps)

    @property
    def device(self) -> torch.device:
        return next(self.denoiser.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        """The denoiser's parameter dtype: inputs are cast to it (float32 for every shipped model; float64 lets
        the reference-parity tests compare without float32's rounding luck at ReLU kinks)."""
        return next(self.denoiser.parameters()).dtype

    # ------------------------------------------------------------------ precompute
    @torch.no_grad()
    def film_tables(self, styles: torch.Tensor) -> torch.Tensor:
        """Stylized FiLM for every sampler step: [N, S] → [N, K, F, 2W] (the hypernetwork's only use)."""
        if self.hyperlora is None:
            raise ValueError("StylizedSampler.film_tables: no hyperlora was given")
        dev = self.device
        return self.hyperlora.film_table(styles.to(dev), self.denoiser, self.timesteps.to(dev))

    # ------------------------------------------------------------------ reverse process
    def sample(self, z_T: torch.Tensor, latent_mask: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor,
               uncond_text: torch.Tensor, uncond_mask: torch.Tensor, *, style: torch.Tensor | None = None,
               has_style: torch.Tensor | None = None, film: torch.Tensor | None = None,
               constraints: MotionConstraints | None = None, return_trajectory: bool = False,
               start_step: int = 0) -> SampleOutput:
        """Run the reverse process from ``z_T`` [B, T', J, D].

        latent_mask [B, T'] bool (True = real frame, a prefix per row); text/text_mask [B, L, E] / [B, L];
        uncond_text/uncond_mask [1 or B, L', E] (the encoding of ""); style [B, S] reference embeddings;
        has_style [B] bool (default: every row when ``style`` or ``film`` is given); film [B, K, F, 2W]
        precomputed tables (rows without a style are ignored) -- when absent they are computed once
        here from ``style`` for the style rows; constraints: per-row ``MotionConstraints``. ``start_step`` k > 0
        runs only steps k..K−1 from a ``z_T`` at level ``timesteps[k]`` (SDEdit, Meng et al. 2022: a clip noised
        part of the way and denoised back).
        """
        cfg, sch, net = self.cfg, self.schedule, self.denoiser
        dev = self.device
        B = z_T.shape[0]
        K = cfg.steps
        if isinstance(start_step, bool) or not isinstance(start_step, int) or not 0 <= start_step < K:
            raise ValueError(f"StylizedSampler: start_step must be an int in [0, {K}), found {start_step!r}")
        z = z_T.to(dev, self.dtype)
        lm = latent_mask.to(dev, torch.bool)
        if tuple(lm.shape) != tuple(z.shape[:2]):
            raise ValueError(f"StylizedSampler: latent_mask {tuple(lm.shape)} does not match z_T {tuple(z.shape)}")
        m = latent_frame_mask(lm, z)
        z = z * m
        lat_len = lm.sum(1).cpu()

        # ---- which rows carry a style, and their tables
        if has_style is None:
            has_style = torch.full((B,), style is not None or film is not None, dtype=torch.bool)
        has_style = torch.as_tensor(has_style, dtype=torch.bool).cpu()
        if has_style.shape != (B,):
            raise ValueError(f"StylizedSampler: has_style must be [{B}], found {tuple(has_style.shape)}")
        sidx = has_style.nonzero().flatten()
        Bs = int(sidx.numel())
        sidx_d = sidx.to(dev)
        if style is not None:
            style = style.to(dev, self.dtype)
            if style.shape[0] != B:
                raise ValueError(f"StylizedSampler: style has {style.shape[0]} rows, expected {B}")
        film_s = None
        if Bs:
            if film is not None:
                if film.shape[0] != B or film.shape[1] != K:
                    raise ValueError(f"StylizedSampler: film must be [B={B}, K={K}, F, 2W], found {tuple(film.shape)}")
                film_s = film.index_select(0, sidx.to(film.device)).to(dev, self.dtype)
            elif style is not None:
                film_s = self.film_tables(style.index_select(0, sidx_d)).to(self.dtype)
            else:
                raise ValueError("StylizedSampler: rows have a style but neither style embeddings nor FiLM tables")
        guide_style = Bs > 0 and cfg.style_guidance and cfg.guidance_lambda > 0
        if guide_style:
            if style is None:
                raise ValueError("StylizedSampler: style guidance needs the reference style embeddings (style=)")
            if self.style_encoder is None:
                raise ValueError("StylizedSampler: style guidance needs a style_encoder")
            s_ref = style.index_select(0, sidx_d)
            lm_s = lm.index_select(0, sidx_d)

        # ---- constrained rows
        cidx = None
        if constraints is not None and cfg.constraint_lambda > 0:
            if constraints.batch_size != B:
                raise ValueError(f"StylizedSampler: constraints are for {constraints.batch_size} rows, expected {B}")
            if self.constraint_guide is None:
                raise ValueError("StylizedSampler: constraints need a constraint_guide (VAE + mean/std)")
            cidx = constraints.active_rows().nonzero().flatten()
            if cidx.numel() == 0:
                cidx = None
            else:
                c_sel = constraints.select(cidx)
                cidx_d = cidx.to(dev)
                lm_c = lm.index_select(0, cidx_d)
                len_c = lat_len.index_select(0, cidx)

        reencode = None
        if guide_style and cfg.guidance_space == "motion":
            if self.constraint_guide is None:
                raise ValueError("StylizedSampler: style guidance in motion space needs a constraint_guide (the VAE)")
            reencode = self.constraint_guide.reencode
        guide_feet = cfg.foot_lambda > 0
        if guide_feet and self.constraint_guide is None:
            raise ValueError("StylizedSampler: foot-contact guidance needs a constraint_guide (VAE + mean/std)")

        # ---- the static part of the batched forward
        L = max(text.shape[1], uncond_text.shape[1])
        text, text_mask = _pad_tokens(text.to(dev, self.dtype), text_mask.to(dev, torch.bool), L)
        if text.shape[0] != B:
            raise ValueError(f"StylizedSampler: text has {text.shape[0]} rows, expected {B}")
        u_tok, u_mask = _pad_tokens(uncond_text.to(dev, self.dtype), uncond_mask.to(dev, torch.bool), L)
        u_tok, u_mask = _rows(u_tok, B, "uncond_text"), _rows(u_mask, B, "uncond_mask")
        tok_in = torch.cat([u_tok, text, text.index_select(0, sidx_d)])
        tmask_in = torch.cat([u_mask, text_mask, text_mask.index_select(0, sidx_d)])
        lm_in = torch.cat([lm, lm, lm.index_select(0, sidx_d)])
        stylized_cfg = cfg.style_cfg == "stylized" and Bs > 0
        if stylized_cfg:  # a fourth branch: the style rows' unconditional prediction under their FiLM
            tok_in = torch.cat([tok_in, u_tok.index_select(0, sidx_d)])
            tmask_in = torch.cat([tmask_in, u_mask.index_select(0, sidx_d)])
            lm_in = torch.cat([lm_in, lm.index_select(0, sidx_d)])

        out = SampleOutput(z0=z, trajectory=[] if return_trajectory else None)
        nan = torch.full((B,), float("nan"))
        for k, (t, t_prev) in enumerate(zip(self.timesteps.tolist(), self.prev_timesteps.tolist())):
            if k < start_step:
                continue
            if out.trajectory is not None:
                out.trajectory.append(z.detach().clone())
            with torch.no_grad():
                base = net.base_film(torch.full((1,), t, dtype=torch.long, device=dev))
                films = [base.expand(2 * B, -1, -1)]
                if Bs:
                    films += [film_s[:, k]] * (2 if stylized_cfg else 1)
                z_s = z.index_select(0, sidx_d)
                z_in = torch.cat([z, z, z_s] + ([z_s] if stylized_cfg else []))
                # The FiLM table carries the timestep (base rows and the style rows' tables), so no t is passed.
                v_all = sch.output_to_v(z_in, net(z_in, None, tok_in, tmask_in, lm_in, film=torch.cat(films)), t)
                v_u, v_t = v_all[:B], v_all[B:2 * B]
                w_text = cfg.text_weight_at(k)
                v = cfg_combine(v_u, v_t, w_text)
                if stylized_cfg:  # text CFG inside the stylized model (SamplerConfig.style_cfg)
                    v = v.index_copy(0, sidx_d, cfg_combine(v_all[2 * B + Bs:], v_all[2 * B:2 * B + Bs],
                                                            cfg.stylized_text_weight_at(k)))
                elif Bs:  # the style rows get the paper's 3-way guidance (docs/design.md §4 "Sampling") in place of text CFG
                    v = v.index_copy(0, sidx_d, cfg3_combine(v_u.index_select(0, sidx_d), v_t.index_select(0, sidx_d),
                                                             v_all[2 * B:], w_text, cfg.w_style))
                v = v * m

            in_window = cfg.guided_at(k)
            if (in_window and (guide_style or cidx is not None)) or guide_feet:
                move = torch.zeros_like(z)
                if guide_style and in_window:
                    g, loss = style_guidance_grad(self.style_encoder, sch, z.index_select(0, sidx_d),
                                                  v.index_select(0, sidx_d), t, lm_s, s_ref, cfg.guidance_rule,
                                                  reencode)
                    step = (reference_unit_step(g, lm_s) if cfg.guidance_rule == "reference"
                            else normalized_step(g, lm_s, cfg.guidance_lambda, cfg.eps))
                    move = move.index_add(0, sidx_d, step)
                    out.style_losses.append((k, nan.clone().index_copy(0, sidx, loss.float().cpu())))
                if cidx is not None and in_window:
                    g, loss = self.constraint_guide.grad(sch, z.index_select(0, cidx_d), v.index_select(0, cidx_d),
                                                         t, len_c, c_sel)
                    move = move.index_add(0, cidx_d, normalized_step(g, lm_c, cfg.constraint_lambda, cfg.eps))
                    out.constraint_losses.append((k, nan.clone().index_copy(0, cidx, loss.float().cpu())))
                if guide_feet:
                    g, loss = self.constraint_guide.foot_grad(sch, z, v, t, lat_len)
                    move = move + normalized_step(g, lm, cfg.foot_lambda, cfg.eps)
                    out.foot_losses.append((k, loss.float().cpu()))
                z = (z - move.detach()) * m

            with torch.no_grad():
                z = sch.step(z, v, t, t_prev) * m
        out.z0 = z.detach()
        if out.trajectory is not None:
            out.trajectory.append(out.z0.clone())
        return out
