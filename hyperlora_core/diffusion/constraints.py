"""Constraint guidance on the decoded motion (docs/design.md §4 "Constraints").

At every guided step the sampler takes ẑ0 = α_t z_t − σ_t v̂ (v̂ detached), decodes it with the VAE,
denormalises it with the dataset mean/std, recovers joint positions with the differentiable
``features_to_joints_torch`` and scores two losses per sample:

* root trajectory: mean over the masked frames of ‖root_xz(t) − target_xz(t)‖² (world x, z of the pelvis)
* keyframes: mean over the masked (frame[, joint]) entries of ‖joint − target‖²

The weighted sum's gradient on z_t then moves z_t by the same normalised step as style guidance
(``constraint_lambda`` · g/(‖g‖+ε)), alongside the style step.

Foot-contact guidance (``SamplerConfig.foot_lambda``; every row, no targets) scores how fast a foot that is
on the floor slides: for the toes (joints 10, 11, the joints foot skating is measured on) the squared planar
speed of each frame step, weighted by a soft contact σ((0.05 m − height) / 0.01 m), averaged over the real
steps (:func:`foot_contact_loss`). It has its own normalised step. Measured trade-off on the embedded
bundle in docs/fidelity.md: skating falls, and so does the walking speed, because the backbone's legs do
not step fast enough for its root velocity.

Decoding is done per group of equal length (``decode_latents``): the VAE's temporal convolutions
would otherwise let the padding of a longer neighbour leak into the last frames of a shorter clip,
and a clip's output must not depend on what shares its batch.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from hyperlora_core.motion import features_to_joints_torch
from hyperlora_core.motion.skeleton import FEATURE_DIM, FEET, FPS, NUM_JOINTS

VAE_UNIT = 4  # feature frames per latent frame
CONTACT_HEIGHT = 0.05  # m: the foot-skating metric's contact height (motion/metrics.py)
CONTACT_SOFTNESS = 0.01  # m: width of the soft contact weight around it


def decode_latents(vae, z: torch.Tensor, latent_lengths: torch.Tensor) -> torch.Tensor:
    """Decode ``z`` [B, T', J, D] row by row groups of equal length → normalised features [B, 4T', 263].

    Each group is decoded at its own length (no padding seen by the decoder); frames past a clip's
    length are zero. Differentiable (used inside constraint guidance).
    """
    B, Tl = z.shape[:2]
    lengths = latent_lengths.tolist()
    pieces: dict[int, torch.Tensor] = {}
    order: list[tuple[int, torch.Tensor]] = []
    for L in sorted(set(lengths)):
        idx = torch.tensor([b for b in range(B) if lengths[b] == L], dtype=torch.long, device=z.device)
        dec = vae.decode(z.index_select(0, idx)[:, :L])
        if dec.shape[1] != L * VAE_UNIT or dec.shape[2] != FEATURE_DIM:
            raise RuntimeError(f"vae.decode: expected [n, {L * VAE_UNIT}, {FEATURE_DIM}], found {tuple(dec.shape)}")
        pieces[L] = dec
        order.append((L, idx))
    out = z.new_zeros((B, Tl * VAE_UNIT, FEATURE_DIM))
    for L, idx in order:
        out = out.index_copy(0, idx, torch.nn.functional.pad(pieces[L], (0, 0, 0, (Tl - L) * VAE_UNIT)))
    return out


def denormalize(features: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    return features * std.to(features) + mean.to(features)


@dataclass
class MotionConstraints:
    """Per-sample targets, all in world coordinates (metres) as ``features_to_joints`` recovers them.

    root_xz        [B, T, 2]  target pelvis (x, z) per feature frame
    root_mask      [B, T]     bool, which frames of ``root_xz`` count (None: every real frame)
    keyframes      [B, T, 22, 3] target joint positions
    keyframe_mask  [B, T] (whole frames) or [B, T, 22] (single joints) bool; required with ``keyframes``

    T may be shorter than the batch's padded frame count (it is padded with "unconstrained"); rows
    whose masks are all False are unconstrained and receive no constraint step.
    """

    root_xz: torch.Tensor | None = None
    root_mask: torch.Tensor | None = None
    keyframes: torch.Tensor | None = None
    keyframe_mask: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.root_xz is None and self.keyframes is None:
            raise ValueError("MotionConstraints: give root_xz, keyframes or both")
        if self.root_xz is not None:
            self.root_xz = torch.as_tensor(self.root_xz, dtype=torch.float32)
            if self.root_xz.ndim != 3 or self.root_xz.shape[-1] != 2:
                raise ValueError(f"MotionConstraints.root_xz: expected [B, T, 2], found {tuple(self.root_xz.shape)}")
            if self.root_mask is None:
                self.root_mask = torch.ones(self.root_xz.shape[:2], dtype=torch.bool)
            self.root_mask = torch.as_tensor(self.root_mask, dtype=torch.bool)
            if tuple(self.root_mask.shape) != tuple(self.root_xz.shape[:2]):
                raise ValueError(f"MotionConstraints.root_mask: expected {tuple(self.root_xz.shape[:2])}, "
                                 f"found {tuple(self.root_mask.shape)}")
        if self.keyframes is not None:
            self.keyframes = torch.as_tensor(self.keyframes, dtype=torch.float32)
            if self.keyframes.ndim != 4 or tuple(self.keyframes.shape[2:]) != (NUM_JOINTS, 3):
                raise ValueError(f"MotionConstraints.keyframes: expected [B, T, {NUM_JOINTS}, 3], "
                                 f"found {tuple(self.keyframes.shape)}")
            if self.keyframe_mask is None:
                raise ValueError("MotionConstraints.keyframe_mask: required with keyframes")
            m = torch.as_tensor(self.keyframe_mask, dtype=torch.bool)
            if m.ndim == 2:
                m = m[..., None].expand(-1, -1, NUM_JOINTS)
            if tuple(m.shape) != tuple(self.keyframes.shape[:3]):
                raise ValueError(f"MotionConstraints.keyframe_mask: expected {tuple(self.keyframes.shape[:2])} or "
                                 f"{tuple(self.keyframes.shape[:3])}, found {tuple(m.shape)}")
            self.keyframe_mask = m
        sizes = {t.shape[0] for t in (self.root_xz, self.keyframes) if t is not None}
        if len(sizes) != 1:
            raise ValueError(f"MotionConstraints: root_xz and keyframes disagree on the batch size: {sorted(sizes)}")

    @property
    def batch_size(self) -> int:
        return (self.root_xz if self.root_xz is not None else self.keyframes).shape[0]

    def active_rows(self) -> torch.Tensor:
        """[B] bool: rows with at least one constrained entry."""
        act = torch.zeros(self.batch_size, dtype=torch.bool)
        if self.root_mask is not None:
            act |= self.root_mask.any(1)
        if self.keyframe_mask is not None:
            act |= self.keyframe_mask.flatten(1).any(1)
        return act

    def select(self, idx: torch.Tensor) -> "MotionConstraints":
        idx = idx.cpu()
        pick = (lambda x: None if x is None else x.index_select(0, idx))
        return MotionConstraints(pick(self.root_xz), pick(self.root_mask), pick(self.keyframes),
                                 pick(self.keyframe_mask))


def _fit_frames(x: torch.Tensor, frames: int) -> torch.Tensor:
    """Crop or zero-pad dim 1 to ``frames`` (padding a mask with False = unconstrained)."""
    if x.shape[1] >= frames:
        return x[:, :frames]
    pad = torch.zeros((x.shape[0], frames - x.shape[1]) + tuple(x.shape[2:]), dtype=x.dtype, device=x.device)
    return torch.cat([x, pad], dim=1)


def constraint_losses(joints: torch.Tensor, frame_lengths: torch.Tensor, c: MotionConstraints) -> dict[str, torch.Tensor]:
    """Per-sample root and keyframe losses ([B] each; 0 where a row has none) on joints [B, T, 22, 3]."""
    B, T = joints.shape[:2]
    dev = joints.device
    real = torch.arange(T, device=dev)[None, :] < frame_lengths.to(dev)[:, None]
    out: dict[str, torch.Tensor] = {}
    if c.root_xz is not None:
        target = _fit_frames(c.root_xz.to(dev), T)
        m = _fit_frames(c.root_mask.to(dev), T) & real
        err = (joints[:, :, 0, [0, 2]] - target).pow(2).sum(-1)
        w = m.to(joints.dtype)
        out["root"] = (err * w).sum(1) / w.sum(1).clamp(min=1.0)
    if c.keyframes is not None:
        target = _fit_frames(c.keyframes.to(dev), T)
        m = _fit_frames(c.keyframe_mask.to(dev), T) & real[..., None]
        err = (joints - target).pow(2).sum(-1)
        w = m.to(joints.dtype)
        out["keyframe"] = (err * w).flatten(1).sum(1) / w.flatten(1).sum(1).clamp(min=1.0)
    return out


def foot_contact_loss(joints: torch.Tensor, frame_lengths: torch.Tensor, fps: float = FPS) -> torch.Tensor:
    """[B] mean over real frame steps of Σ_toes σ((0.05 − h) / 0.01) · ‖Δ(x, z)‖² · fps² (m²/s²), joints [B, T, 22, 3]."""
    T = joints.shape[1]
    real = (torch.arange(T, device=joints.device)[None, :] < frame_lengths.to(joints.device)[:, None]).to(joints.dtype)
    feet = joints[:, :, list(FEET)]
    speed2 = (feet[:, 1:, :, [0, 2]] - feet[:, :-1, :, [0, 2]]).pow(2).sum(-1) * fps**2
    contact = torch.sigmoid((CONTACT_HEIGHT - feet[:, :-1, :, 1]) / CONTACT_SOFTNESS)
    steps = (real[:, 1:] * real[:, :-1])[..., None]
    return (contact * speed2 * steps).sum((1, 2)) / steps.sum((1, 2)).clamp(min=1.0)


class ConstraintGuide:
    """Decodes ẑ0 → joints and scores ``MotionConstraints``; the sampler differentiates it w.r.t. z_t."""

    def __init__(self, vae, mean, std, root_weight: float = 1.0, keyframe_weight: float = 1.0):
        self.vae = vae
        self.mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        self.std = torch.as_tensor(std, dtype=torch.float32).reshape(-1)
        if self.mean.shape != (FEATURE_DIM,) or self.std.shape != (FEATURE_DIM,):
            raise ValueError(f"ConstraintGuide: mean/std must be ({FEATURE_DIM},), found "
                             f"{tuple(self.mean.shape)} / {tuple(self.std.shape)}")
        self.root_weight = float(root_weight)
        self.keyframe_weight = float(keyframe_weight)

    def joints(self, z0_hat: torch.Tensor, latent_lengths: torch.Tensor) -> torch.Tensor:
        feats = denormalize(decode_latents(self.vae, z0_hat, latent_lengths), self.mean, self.std)
        return features_to_joints_torch(feats, latent_lengths * VAE_UNIT)

    def losses(self, z0_hat: torch.Tensor, latent_lengths: torch.Tensor, c: MotionConstraints) -> dict[str, torch.Tensor]:
        return constraint_losses(self.joints(z0_hat, latent_lengths), latent_lengths * VAE_UNIT, c)

    def loss(self, z0_hat: torch.Tensor, latent_lengths: torch.Tensor, c: MotionConstraints) -> torch.Tensor:
        """Weighted per-sample constraint loss [B]."""
        parts = self.losses(z0_hat, latent_lengths, c)
        total = z0_hat.new_zeros(z0_hat.shape[0])
        if "root" in parts:
            total = total + self.root_weight * parts["root"]
        if "keyframe" in parts:
            total = total + self.keyframe_weight * parts["keyframe"]
        return total

    def reencode(self, z0_hat: torch.Tensor, latent_mask: torch.Tensor) -> torch.Tensor:
        """E(D(ẑ0)): decoded to normalised features and encoded back (the posterior mean), differentiably;
        frames past each clip's end stay masked on both sides."""
        x = self.vae.decode(z0_hat)
        mean, _ = self.vae.encode(x, latent_mask.repeat_interleave(VAE_UNIT, dim=1)[:, : x.shape[1]])
        return mean

    def foot_grad(self, schedule, z_t: torch.Tensor, v_hat: torch.Tensor, t: int,
                  latent_lengths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(∇_{z_t} foot_contact_loss, loss [B]) with ẑ0 = α_t z_t − σ_t v̂, v̂ detached."""
        with torch.enable_grad():
            z = z_t.detach().requires_grad_(True)
            joints = self.joints(schedule.predict_x0(z, v_hat.detach(), t), latent_lengths)
            loss = foot_contact_loss(joints, latent_lengths * VAE_UNIT)
            (g,) = torch.autograd.grad(loss.sum(), z)
        return g, loss.detach()

    def grad(self, schedule, z_t: torch.Tensor, v_hat: torch.Tensor, t: int, latent_lengths: torch.Tensor,
             c: MotionConstraints) -> tuple[torch.Tensor, torch.Tensor]:
        """(∇_{z_t} loss, loss [B]) with ẑ0 = α_t z_t − σ_t v̂, v̂ detached."""
        with torch.enable_grad():
            z = z_t.detach().requires_grad_(True)
            loss = self.loss(schedule.predict_x0(z, v_hat.detach(), t), latent_lengths, c)
            (g,) = torch.autograd.grad(loss.sum(), z)
        return g, loss.detach()
