"""ST-VAE: 263-d HumanML3D frames <-> latent ``[T/4, 7, D]`` (docs/design.md §4; SALAD's skeleton-aware VAE).

Encoder: the frame is split into 22 per-joint vectors (:func:`joint_feature_indices`) -- root
``[rot vel, lin vel x z, height, local vel]`` (7), joints 1..21 ``[ric 3, rot6d 6, local vel 3]`` (12)
and joints 7, 10, 8, 11 with their foot-contact bit appended (13) -- each mapped by its own MLP to D;
then two levels of (ResSTConv × (1 + n_extra), STPool) take 22 joints × T frames to 7 × T/4; a per-joint
Linear (``dist``) gives mean and logvar. The decoder mirrors it (STUnpool + ResSTConvs, twice) and
per-joint heads whose outputs are scattered back into the exact 263 layout.

State-dict keys equal SALAD's (``motion_enc.layers.<j>.<0|2>``, ``conv_enc.layers.<l>.<k>...``,
``conv_dec...``, ``motion_dec...``, ``dist.weight [7, D, 2D]``), read from the SALAD VAE code
(``models/vae/encdec.py``, ``models/vae/model.py``) as vendored in public style-salad forks.

Masks (ours; SALAD encodes unpadded clips): ``encode(x, mask)`` keeps padded frames out of every
temporal convolution and pooling window, so real latent frames do not depend on the padding; latent
frames that hold no real frame come back as zeros (mean and logvar).
"""
from __future__ import annotations

import torch
import torch.nn as nn

from hyperlora_core.motion.skeleton import FEATURE_DIM, FEATURE_SLICES, NUM_JOINTS

from .config import VAEConfig
from .skeleton_conv import LEVEL_EDGES, LEVEL_JOINTS, MultiLinear, ResSTConv, STPool, STUnpool, activation, masked

__all__ = ["STVAE", "joint_feature_indices", "split_joint_features", "merge_joint_features",
           "latent_mask_from_frames", "TIME_DOWNSAMPLE", "LATENT_JOINTS"]

TIME_DOWNSAMPLE = 4  # two ×2 temporal poolings
LATENT_JOINTS = LEVEL_JOINTS[-1]  # 7


def joint_feature_indices(contact_joints: tuple[int, ...] = (7, 10, 8, 11)) -> list[list[int]]:
    """For each of the 22 joints, the positions of its features in the 263-d frame, in the order the
    per-joint MLP sees them (SALAD's split). Concatenated they are a permutation of ``range(263)``."""
    ric0 = FEATURE_SLICES["ric"].start
    rot0 = FEATURE_SLICES["rot6d"].start
    vel0 = FEATURE_SLICES["local_vel"].start
    con0 = FEATURE_SLICES["contacts"].start
    root = list(range(FEATURE_SLICES["root_rot_vel"].start, FEATURE_SLICES["root_height"].stop))
    out = [root + list(range(vel0, vel0 + 3))]
    for i in range(1, NUM_JOINTS):
        idx = list(range(ric0 + 3 * (i - 1), ric0 + 3 * i))
        idx += list(range(rot0 + 6 * (i - 1), rot0 + 6 * i))
        idx += list(range(vel0 + 3 * i, vel0 + 3 * (i + 1)))
        out.append(idx)
    for c, j in enumerate(contact_joints):
        out[j].append(con0 + c)  # the contact bit is the last input (and output) of its joint
    return out


def split_joint_features(x: torch.Tensor, indices: list[list[int]]) -> list[torch.Tensor]:
    """``x [..., 263]`` -> 22 tensors ``[..., d_j]``."""
    return [x[..., idx] for idx in indices]


def merge_joint_features(parts: list[torch.Tensor], indices: list[list[int]]) -> torch.Tensor:
    """Inverse of :func:`split_joint_features`: scatter per-joint vectors back into the 263 layout."""
    flat = [i for idx in indices for i in idx]
    inverse = torch.empty(len(flat), dtype=torch.long)
    inverse[torch.tensor(flat)] = torch.arange(len(flat))
    return torch.cat(parts, dim=-1)[..., inverse.to(parts[0].device)]


def latent_mask_from_frames(mask: torch.Tensor) -> torch.Tensor:
    """Frame mask ``[B, T]`` -> latent-frame mask ``[B, T/4]``: a latent frame is real when any of its
    four frames is (the same as the encoder's own pooled mask)."""
    b, t = mask.shape
    if t % TIME_DOWNSAMPLE:
        raise ValueError(f"frame count must be a multiple of {TIME_DOWNSAMPLE}, got {t}")
    return mask.reshape(b, t // TIME_DOWNSAMPLE, TIME_DOWNSAMPLE).any(dim=2)


def _mlp(d_in: int, d_hidden: int, d_out: int, act: str) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), activation(act), nn.Linear(d_hidden, d_out))


class MotionEncoder(nn.Module):
    """Per-joint input MLPs (feature vector of joint j -> D)."""

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        self.indices = joint_feature_indices(cfg.contact_joints)
        self.layers = nn.ModuleList(
            [_mlp(len(idx), cfg.latent_dim, cfg.latent_dim, cfg.activation) for idx in self.indices])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        parts = split_joint_features(x, self.indices)
        return torch.stack([layer(p) for layer, p in zip(self.layers, parts)], dim=2)  # [B, T, 22, D]


class MotionDecoder(nn.Module):
    """Per-joint output heads (D -> feature vector of joint j), reassembled into 263 features."""

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        self.indices = joint_feature_indices(cfg.contact_joints)
        self.layers = nn.ModuleList(
            [_mlp(cfg.latent_dim, cfg.latent_dim, len(idx), cfg.activation) for idx in self.indices])

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        parts = [layer(h[:, :, j]) for j, layer in enumerate(self.layers)]
        return merge_joint_features(parts, self.indices)


class STConvEncoder(nn.Module):
    """``layers[l]`` = (ResSTConv × (1 + n_extra) on level-l graph, STPool(l)); l = 0, 1."""

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        self.layers = nn.ModuleList()
        for level in range(cfg.n_layers):
            convs = [ResSTConv(LEVEL_EDGES[level], LEVEL_JOINTS[level], cfg.latent_dim, cfg.kernel_size,
                               cfg.activation, cfg.norm, cfg.dropout) for _ in range(cfg.n_extra_layers + 1)]
            self.layers.append(nn.Sequential(*convs, STPool(level)))

    def forward(self, h: torch.Tensor, mask: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        for seq in self.layers:
            for layer in seq:
                if isinstance(layer, STPool):
                    h, mask = layer(h, mask)
                else:
                    h = layer(h, mask)
        return h, mask


class STConvDecoder(nn.Module):
    """``layers[l]`` = (STUnpool, ResSTConv × (1 + n_extra)) from 7 -> 12 -> 22 joints."""

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        self.layers = nn.ModuleList()
        for level in reversed(range(cfg.n_layers)):  # unpool level 1 (7 -> 12), then level 0 (12 -> 22)
            convs = [ResSTConv(LEVEL_EDGES[level], LEVEL_JOINTS[level], cfg.latent_dim, cfg.kernel_size,
                               cfg.activation, cfg.norm, cfg.dropout) for _ in range(cfg.n_extra_layers + 1)]
            self.layers.append(nn.Sequential(STUnpool(level), *convs))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        for seq in self.layers:
            for layer in seq:
                z = layer(z)
        return z


class STVAE(nn.Module):
    """The skeleto-temporal VAE of docs/design.md §4 (SALAD's VAE, the frozen backbone).

    ``encode(x [B,T,263], mask [B,T]) -> (mean, logvar)`` each ``[B, T/4, 7, D]``;
    ``decode(z [B,T',7,D]) -> [B, 4T', 263]``; inputs and outputs are normalised features.
    """

    def __init__(self, cfg: VAEConfig):
        super().__init__()
        self.cfg = cfg
        self.motion_enc = MotionEncoder(cfg)
        self.motion_dec = MotionDecoder(cfg)
        self.conv_enc = STConvEncoder(cfg)
        self.conv_dec = STConvDecoder(cfg)
        self.dist = MultiLinear(cfg.latent_dim, 2 * cfg.latent_dim, LATENT_JOINTS)
        # Per-channel latent standardisation (identity unless set). Not in the state dict, so SALAD
        # checkpoints and older bundles load unchanged; a bundle that sets it stores it with its feature
        # statistics. Why: docs/fidelity.md ("Latent standardisation").
        self.register_buffer("latent_mean", torch.zeros(LATENT_JOINTS, cfg.latent_dim), persistent=False)
        self.register_buffer("latent_std", torch.ones(LATENT_JOINTS, cfg.latent_dim), persistent=False)

    @property
    def latent_dim(self) -> int:
        return self.cfg.latent_dim

    @property
    def standardises_latents(self) -> bool:
        return bool((self.latent_mean != 0).any() or (self.latent_std != 1).any())

    def set_latent_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """From now on ``encode`` returns ``(z - mean) / std`` and ``decode`` takes that back (both [7, D])."""
        shape = (LATENT_JOINTS, self.cfg.latent_dim)
        mean, std = torch.as_tensor(mean, dtype=torch.float32), torch.as_tensor(std, dtype=torch.float32)
        for name, t in (("latent_mean", mean), ("latent_std", std)):
            if tuple(t.shape) != shape or not bool(torch.isfinite(t).all()):
                raise ValueError(f"STVAE.set_latent_stats: {name} must be a finite {list(shape)} tensor, "
                                 f"found {list(t.shape)}{'' if bool(torch.isfinite(t).all()) else ' with NaN/inf'}")
        if not bool((std > 0).all()):
            raise ValueError(f"STVAE.set_latent_stats: latent_std must be > 0, found min {float(std.min()):g}")
        self.latent_mean.copy_(mean.to(self.latent_mean))
        self.latent_std.copy_(std.to(self.latent_std))

    def encode(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        if x.dim() != 3 or x.shape[-1] != FEATURE_DIM:
            raise ValueError(f"STVAE.encode: expected x [B, T, {FEATURE_DIM}], got {tuple(x.shape)}")
        b, t, _ = x.shape
        if t % TIME_DOWNSAMPLE:
            raise ValueError(f"STVAE.encode: T must be a multiple of {TIME_DOWNSAMPLE}, got {t}")
        if mask is not None:
            if mask.shape != (b, t):
                raise ValueError(f"STVAE.encode: expected mask [{b}, {t}], got {tuple(mask.shape)}")
            mask = mask.to(torch.bool)
            x = masked(x, mask)
        h = self.motion_enc(x)
        h, latent_mask = self.conv_enc(h, mask)
        mean, logvar = self.dist(h).chunk(2, dim=-1)
        mean = (mean - self.latent_mean) / self.latent_std
        logvar = logvar - 2.0 * torch.log(self.latent_std)
        if latent_mask is not None:
            mean, logvar = masked(mean, latent_mask), masked(logvar, latent_mask)
        return mean, logvar

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        if z.dim() != 4 or z.shape[2] != LATENT_JOINTS or z.shape[3] != self.cfg.latent_dim:
            raise ValueError(f"STVAE.decode: expected z [B, T', {LATENT_JOINTS}, {self.cfg.latent_dim}], "
                             f"got {tuple(z.shape)}")
        return self.motion_dec(self.conv_dec(z * self.latent_std + self.latent_mean))

    @staticmethod
    def reparameterize(mean: torch.Tensor, logvar: torch.Tensor,
                       generator: torch.Generator | None = None) -> torch.Tensor:
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        return mean + eps * torch.exp(0.5 * logvar)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None, sample: bool = True,
                generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Training pass: ``(reconstruction [B,T,263], mean, logvar)``; ``sample=False`` decodes the mean."""
        mean, logvar = self.encode(x, mask)
        z = self.reparameterize(mean, logvar, generator) if sample else mean
        return self.decode(z), mean, logvar
