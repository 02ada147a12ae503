"""Bundle-level generation: prompts × style references → 263-d features, joints and embeddings.

``generate(bundle, texts, style_refs, lengths, seeds, cfg)`` runs the whole path for a batch:

1. lengths are rounded down to the VAE unit (4 feature frames per latent frame);
2. each distinct style reference (T_ref, 263) is normalised with the bundle's mean/std, encoded with
   the VAE **mean** (never a sampled latent, so a reference always gives the same s) and read by f_θ;
   its FiLM tables are computed once (or taken from the caller's precompute);
3. prompts and ``""`` are encoded by the bundle's text encoder;
4. per-sample seeded noise → ``StylizedSampler`` → z0;
5. z0 is decoded per length group, denormalised, turned into joints, and f_θ(z0) is recorded so a
   caller can see how close the generated clip's style came to the reference's.

``bundle`` is a ``hyperlora_core.models.bundle.ModelBundle``: only its ``vae``, ``denoiser``,
``style_encoder``, ``hyperlora``, ``text_encoder``, ``mean`` and ``std`` are used (and its
``style_prototypes`` under ``SamplerConfig.reference_fit_gate``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.motion import features_to_joints_torch
from hyperlora_core.motion.skeleton import FEATURE_DIM

from .config import SamplerConfig
from .constraints import VAE_UNIT, ConstraintGuide, MotionConstraints, decode_latents, denormalize
from .reference_fit import reference_film_tables
from .sampler import StylizedSampler, initial_noise, lengths_to_mask
from .schedule import DDIMSchedule

StyleRef = "np.ndarray | None"


class TextFeatures(NamedTuple):
    """Precomputed text encodings (the batch pipeline's cache): the prompts' and the empty prompt's."""

    tokens: torch.Tensor  # [B, L, E]
    mask: torch.Tensor  # [B, L] bool
    uncond_tokens: torch.Tensor  # [1, L', E]
    uncond_mask: torch.Tensor  # [1, L'] bool


@dataclass
class GenerationResult:
    """One batch of generated clips, unpadded per clip.

    features    list of (T_b, 263) float32, denormalised HumanML3D features
    joints      list of (T_b, 22, 3) float32
    latents     list of (T_b/4, J, D) float32 (the sampler's z0)
    lengths     (B,) int64 feature frames (multiples of 4)
    has_style   (B,) bool
    style_embeddings            (B, S) float32 f_θ of each row's reference (NaN rows without one)
    generated_style_embeddings  (B, S) float32 f_θ of each generated latent
    seeds       (B,) int64 (−1 where the start was not seeded noise, e.g. transfer)
    """

    features: list[np.ndarray]
    joints: list[np.ndarray]
    latents: list[np.ndarray]
    lengths: np.ndarray
    has_style: np.ndarray
    style_embeddings: np.ndarray
    generated_style_embeddings: np.ndarray
    seeds: np.ndarray

    def __len__(self) -> int:
        return len(self.features)

    def padded(self, frames: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(features [B, T, 263] zero-padded, lengths [B]); T = the longest clip unless given."""
        T = int(self.lengths.max()) if frames is None else int(frames)
        if len(self) and T < int(self.lengths.max()):
            raise ValueError(f"GenerationResult.padded: {T} frames is shorter than the longest clip")
        out = np.zeros((len(self), T, FEATURE_DIM), dtype=np.float32)
        for b, f in enumerate(self.features):
            out[b, : f.shape[0]] = f
        return out, self.lengths.copy()


# ---------------------------------------------------------------------------------------------- helpers

def round_lengths(lengths: Sequence[int], unit: int = VAE_UNIT) -> np.ndarray:
    """Round feature-frame counts down to a multiple of ``unit`` (HumanML3D's convention)."""
    arr = np.asarray([int(n) for n in lengths], dtype=np.int64)
    if arr.size and int(arr.min()) < unit:
        raise ValueError(f"lengths: every clip needs at least {unit} frames, found {arr.tolist()}")
    return arr // unit * unit


def bundle_device(bundle) -> torch.device:
    return next(bundle.denoiser.parameters()).device


def _stats(bundle) -> tuple[torch.Tensor, torch.Tensor]:
    mean = torch.as_tensor(np.asarray(bundle.mean, dtype=np.float32)).reshape(-1)
    std = torch.as_tensor(np.asarray(bundle.std, dtype=np.float32)).reshape(-1)
    return mean, std


def _as_features(x, what: str) -> np.ndarray:
    arr = np.asarray(x.detach().cpu().numpy() if torch.is_tensor(x) else x, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != FEATURE_DIM:
        raise ValueError(f"{what}: expected an array (T, {FEATURE_DIM}), found shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what}: contains NaN or inf")
    return arr


@torch.no_grad()
def encode_motion(bundle, clips: Sequence[np.ndarray], what: str = "clip") -> tuple[torch.Tensor, torch.Tensor]:
    """Encode denormalised feature clips with the VAE mean → (latents [N, T'max, J, D], latent lengths [N]).

    Each clip is cut to a multiple of 4 frames; clips are encoded in groups of equal length (no
    padding ever enters the encoder), so a clip's latent does not depend on its neighbours.
    """
    dev = bundle_device(bundle)
    mean, std = _stats(bundle)
    arrs = [_as_features(c, f"{what} {i}") for i, c in enumerate(clips)]
    lengths = round_lengths([a.shape[0] for a in arrs])
    groups: dict[int, list[int]] = {}
    for i, n in enumerate(lengths.tolist()):
        groups.setdefault(n, []).append(i)
    lat: list[torch.Tensor | None] = [None] * len(arrs)
    for n, idx in groups.items():
        x = torch.from_numpy(np.stack([arrs[i][:n] for i in idx]))
        x = ((x - mean) / std).to(dev)
        mu, _ = bundle.vae.encode(x, torch.ones(x.shape[:2], dtype=torch.bool, device=dev))
        for j, i in enumerate(idx):
            lat[i] = mu[j]
    lat_len = torch.as_tensor(lengths // VAE_UNIT, dtype=torch.long)
    Tl = int(lat_len.max())
    out = torch.zeros((len(arrs), Tl) + tuple(lat[0].shape[1:]), dtype=torch.float32, device=dev)
    for i, z in enumerate(lat):
        out[i, : z.shape[0]] = z
    return out, lat_len


@torch.no_grad()
def encode_style_refs(bundle, refs: Sequence[np.ndarray]) -> torch.Tensor:
    """Style embeddings s = f_θ(VAE mean of each reference) → [N, S] (deterministic per reference)."""
    if len(refs) == 0:
        raise ValueError("encode_style_refs: no references")
    z, lat_len = encode_motion(bundle, refs, what="style reference")
    return bundle.style_encoder(z, lengths_to_mask(lat_len, z.shape[1]).to(z.device)).float()


def style_film_tables(bundle, sampler: StylizedSampler, refs: Sequence[np.ndarray], embeddings: torch.Tensor,
                      captions: Sequence[str | None] | None = None) -> torch.Tensor:
    """The FiLM tables ``[N, K, F, 2W]`` of ``refs`` (their f_θ ``embeddings [N, S]``): f_ψ's (the paper's), or with
    ``reference_fit_steps`` > 0 factors fitted to each reference (diffusion/reference_fit.py), under its caption
    (``captions``, where known) when the sampler's ``reference_fit_prompt`` is "caption"; with
    ``reference_fit_until`` < 1 the fitted tables at the noisy steps and f_ψ's after them. With
    ``reference_fit_gate`` only the references :func:`fitted_references` marks are fitted; the others keep f_ψ's."""
    if not sampler.cfg.reference_fit_steps:
        return sampler.film_tables(embeddings)
    fit = fitted_references(bundle, sampler.cfg, embeddings)
    if not fit.any():
        return sampler.film_tables(embeddings)
    idx = [i for i in range(len(refs)) if bool(fit[i])]
    caps = list(captions) if captions is not None else [None] * len(refs)
    latents = []
    for i in idx:
        z, lat_len = encode_motion(bundle, [refs[i]], what=f"style reference {i}")
        latents.append(z[0, : int(lat_len[0])])
    sel = embeddings[idx]
    fitted = with_hypernetwork_tail(sampler, reference_film_tables(bundle, sampler, latents, sel,
                                                                   [caps[i] for i in idx]), sel)
    if len(idx) == len(refs):
        return fitted
    with torch.no_grad():
        tables = sampler.film_tables(embeddings).to(fitted).clone()
    tables[torch.as_tensor(idx, device=tables.device)] = fitted
    return tables


def fitted_references(bundle, cfg: SamplerConfig, embeddings: torch.Tensor) -> torch.Tensor:
    """[N] bool: which references of f_θ ``embeddings [N, S]`` a sampler of ``cfg`` fits (none without a reference
    fit; all without ``reference_fit_gate``; with it those outside every trained style, models/prototypes.py)."""
    n = int(embeddings.shape[0])
    if not cfg.reference_fit_steps:
        return torch.zeros(n, dtype=torch.bool)
    if not cfg.reference_fit_gate:
        return torch.ones(n, dtype=torch.bool)
    protos = getattr(bundle, "style_prototypes", None)
    if protos is None:
        raise InputError("sampler.reference_fit_gate", "the bundle has no style prototypes to gate the fit by",
                         expected="a bundle trained or completed with them (jobs/train.py --prototypes-only)",
                         found="none")
    return ~protos.inside(embeddings)


def with_hypernetwork_tail(sampler: StylizedSampler, fitted: torch.Tensor, embeddings: torch.Tensor) -> torch.Tensor:
    """Fitted tables ``[N, K, F, 2W]`` with f_ψ's in place of every step after the sampler's
    ``reference_fit_until`` (the same tensor when the fit covers every step)."""
    k = sampler.cfg.fitted_steps()
    if k >= fitted.shape[1]:
        return fitted
    with torch.no_grad():
        return torch.cat([fitted[:, :k], sampler.film_tables(embeddings)[:, k:].to(fitted)], dim=1)


def _checked_sampler(sampler: StylizedSampler | None, bundle, cfg: SamplerConfig) -> StylizedSampler:
    if sampler is None:
        return make_sampler(bundle, cfg)
    if sampler.cfg != cfg or sampler.denoiser is not bundle.denoiser:
        raise ValueError("sampler: made from another bundle or SamplerConfig than this call's")
    return sampler


def make_sampler(bundle, cfg: SamplerConfig = SamplerConfig()) -> StylizedSampler:
    mean, std = _stats(bundle)
    guide = ConstraintGuide(bundle.vae, mean, std, cfg.root_weight, cfg.keyframe_weight)
    schedule = DDIMSchedule.from_config(bundle.config.diffusion, cfg.steps_offset)  # the one it was trained on
    return StylizedSampler(bundle.denoiser, bundle.style_encoder, bundle.hyperlora, cfg=cfg, schedule=schedule,
                           constraint_guide=guide)


def encode_texts(bundle, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(tokens, mask) of ``texts`` and of "" (the unconditional prompt), as the sampler takes them."""
    texts = [str(t) for t in texts]
    tok, mask = bundle.text_encoder.encode(texts)
    u_tok, u_mask = bundle.text_encoder.encode([""])
    return (torch.as_tensor(tok, dtype=torch.float32), torch.as_tensor(mask, dtype=torch.bool),
            torch.as_tensor(u_tok, dtype=torch.float32), torch.as_tensor(u_mask, dtype=torch.bool))


def _style_inputs(bundle, sampler: StylizedSampler, B: int, style_refs, style_embeddings, film_tables,
                  style_mask=None, style_captions=None):
    """→ (has_style [B] bool, style [B, S] or None, film [B, K, F, 2W] or None).

    References are deduplicated by object identity, so a batch reusing one reference array encodes
    it and runs the hypernetwork for it once. With precomputed ``style_embeddings``, ``style_mask``
    [B] bool says which rows are stylized (their embeddings must be finite); without it a NaN row
    means "no style".
    """
    if style_embeddings is not None:
        style = torch.as_tensor(style_embeddings, dtype=torch.float32)
        if style.shape[0] != B:
            raise ValueError(f"style_embeddings: {style.shape[0]} rows for {B} prompts")
        if style_mask is not None:
            has = torch.as_tensor(style_mask)
            if has.dtype != torch.bool or tuple(has.shape) != (B,):
                raise ValueError(f"style_mask: expected a bool tensor of shape ({B},), found "
                                 f"{has.dtype} {tuple(has.shape)}")
            if not bool(torch.isfinite(style[has]).all()):
                raise ValueError("style_embeddings: a stylized row (style_mask True) is not finite")
        else:
            has = torch.isfinite(style).all(1)
        if style_refs is not None:
            has &= torch.tensor([r is not None for r in style_refs], dtype=torch.bool)
        style = torch.where(has[:, None], style, torch.zeros_like(style))
    else:
        refs = list(style_refs) if style_refs is not None else [None] * B
        if len(refs) != B:
            raise ValueError(f"style_refs: {len(refs)} references for {B} prompts")
        has = torch.tensor([r is not None for r in refs], dtype=torch.bool)
        if not bool(has.any()):
            return has, None, None
        caps = list(style_captions) if style_captions is not None else [None] * B
        if len(caps) != B:
            raise ValueError(f"style_captions: {len(caps)} captions for {B} prompts")
        uniq: dict[int, int] = {}
        order: list[np.ndarray] = []
        order_caps: list[str | None] = []
        slot = []
        for r, cap in zip(refs, caps):
            if r is None:
                slot.append(-1)
                continue
            if id(r) not in uniq:  # a reference's caption is its first row's
                uniq[id(r)] = len(order)
                order.append(r)
                order_caps.append(cap)
            slot.append(uniq[id(r)])
        emb = encode_style_refs(bundle, order)
        slot_t = torch.tensor([max(s, 0) for s in slot], dtype=torch.long, device=emb.device)
        style = emb.index_select(0, slot_t) * has.to(emb.device)[:, None].to(emb.dtype)
        if film_tables is None:
            tables = style_film_tables(bundle, sampler, order, emb, order_caps)
            film_tables = tables.index_select(0, slot_t)
    if not bool(has.any()):
        return has, None, None
    film = None
    if film_tables is not None:
        film = torch.as_tensor(film_tables, dtype=torch.float32)
        if film.shape[0] != B:
            raise ValueError(f"film_tables: {film.shape[0]} rows for {B} prompts")
    return has, style, film


@torch.no_grad()
def finish(bundle, z0: torch.Tensor, latent_lengths: torch.Tensor, has_style: torch.Tensor,
           style: torch.Tensor | None, seeds) -> GenerationResult:
    """Decode z0 per length, denormalise, recover joints, embed the generated clips."""
    mean, std = _stats(bundle)
    lat_len = torch.as_tensor(latent_lengths, dtype=torch.long).cpu()
    lm = lengths_to_mask(lat_len, z0.shape[1]).to(z0.device)
    feats = denormalize(decode_latents(bundle.vae, z0, lat_len), mean, std)
    frames = lat_len * VAE_UNIT
    joints = features_to_joints_torch(feats, frames.to(feats.device))
    gen_s = bundle.style_encoder(z0, lm).float().cpu().numpy()
    B = z0.shape[0]
    S = gen_s.shape[1]
    ref_s = np.full((B, S), np.nan, dtype=np.float32)
    hs = has_style.cpu().numpy().astype(bool)
    if style is not None and hs.any():
        ref_s[hs] = style.float().cpu().numpy()[hs]
    f_np, j_np, z_np = feats.float().cpu().numpy(), joints.float().cpu().numpy(), z0.float().cpu().numpy()
    n_fr = frames.numpy()
    return GenerationResult(
        features=[np.ascontiguousarray(f_np[b, : n_fr[b]]) for b in range(B)],
        joints=[np.ascontiguousarray(j_np[b, : n_fr[b]]) for b in range(B)],
        latents=[np.ascontiguousarray(z_np[b, : int(lat_len[b])]) for b in range(B)],
        lengths=n_fr.astype(np.int64),
        has_style=hs,
        style_embeddings=ref_s,
        generated_style_embeddings=gen_s.astype(np.float32),
        seeds=np.asarray(seeds, dtype=np.int64),
    )


def run_from_noise(bundle, sampler: StylizedSampler, z_T: torch.Tensor, latent_lengths: torch.Tensor,
                   texts: Sequence[str], style_refs, seeds, *, style_embeddings=None, film_tables=None,
                   style_mask=None, constraints: MotionConstraints | None = None,
                   text_features: TextFeatures | None = None, style_captions=None) -> GenerationResult:
    """The shared tail of ``generate`` and ``transfer``: reverse process from ``z_T``, then ``finish``.

    ``text_features`` (:class:`TextFeatures`, or the same four tensors as a tuple) replaces the text
    encoder (the batch pipeline's precomputed cache).
    """
    B = z_T.shape[0]
    if len(texts) != B:
        raise ValueError(f"texts: {len(texts)} prompts for {B} clips")
    if text_features is None:
        tok, mask, u_tok, u_mask = encode_texts(bundle, texts)
    else:
        tok, mask, u_tok, u_mask = (torch.as_tensor(t) for t in text_features)
        if tok.shape[0] != B:
            raise ValueError(f"text_features: {tok.shape[0]} rows for {B} clips")
        tok, u_tok, mask, u_mask = tok.float(), u_tok.float(), mask.bool(), u_mask.bool()
    has, style, film = _style_inputs(bundle, sampler, B, style_refs, style_embeddings, film_tables, style_mask,
                                     style_captions)
    lm = lengths_to_mask(latent_lengths, z_T.shape[1])
    out = sampler.sample(z_T, lm, tok, mask, u_tok, u_mask, style=style, has_style=has, film=film,
                         constraints=constraints)
    return finish(bundle, out.z0, latent_lengths, has, style, seeds)


def latent_shape(bundle) -> tuple[int, int]:
    """(J', D) of the bundle's latent, from its config (every ModelBundle, embedded or imported, has one)."""
    return int(bundle.config.denoiser.num_joints), int(bundle.config.vae.latent_dim)


# ---------------------------------------------------------------------------------------------- entry point

def generate(bundle, texts: Sequence[str], style_refs: Sequence[StyleRef] | None, lengths: Sequence[int],
             seeds: Sequence[int], cfg: SamplerConfig = SamplerConfig(), *, style_embeddings=None,
             film_tables=None, style_mask=None, constraints: MotionConstraints | None = None,
             text_features: TextFeatures | None = None, sampler: StylizedSampler | None = None,
             style_captions: Sequence[str | None] | None = None) -> GenerationResult:
    """Generate one clip per prompt.

    texts        B prompts
    style_refs   B style references, each a denormalised (T_ref, 263) feature array or None (no style:
                 plain text CFG for that row); None for an unstylized batch
    lengths      B feature-frame counts (rounded down to multiples of 4)
    seeds        B ints; row b's initial noise depends only on seeds[b] and its length
    cfg          sampler settings
    style_embeddings / film_tables  optional precomputed [B, S] / [B, K, F, 2W] per row (the batch
                 pipeline's cache); given, the references are not encoded
    style_mask   with precomputed embeddings: [B] bool, which rows are stylized (None: NaN rows = no style)
    constraints  optional per-row root-trajectory / keyframe targets
    text_features  optional precomputed :class:`TextFeatures`, see ``run_from_noise``
    sampler      a :func:`make_sampler` result to reuse across batches (it must have been made from
                 this ``bundle`` and ``cfg``); None builds one
    style_captions  optional B captions of the references (None where unknown), read only by a reference fit
                 with ``cfg.reference_fit_prompt="caption"``
    """
    B = len(texts)
    if len(lengths) != B or len(seeds) != B:
        raise ValueError(f"generate: {B} prompts, {len(lengths)} lengths, {len(seeds)} seeds")
    frames = round_lengths(lengths)
    lat_len = torch.as_tensor(frames // VAE_UNIT, dtype=torch.long)
    J, D = latent_shape(bundle)
    z_T = initial_noise(seeds, lat_len.tolist(), J, D)
    sampler = _checked_sampler(sampler, bundle, cfg)
    return run_from_noise(bundle, sampler, z_T, lat_len, texts, style_refs, seeds,
                          style_embeddings=style_embeddings, film_tables=film_tables, style_mask=style_mask,
                          constraints=constraints, text_features=text_features, style_captions=style_captions)
