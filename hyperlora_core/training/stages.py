"""The three training stages of docs/design.md §4: ST-VAE, denoiser (the backbone), HyperLoRA adapter.

The backbone (VAE + denoiser) is what the paper takes from SALAD; here it is trained on the embedded
corpus so the project runs with no download. The adapter stage is the paper's (Sec. 3.3 Training):
backbone frozen, ``L_vel + λ_supcon · L_supcon``, where L_vel is the v-prediction diffusion loss of the
stylized denoiser on a target clip whose style reference is another clip of the same style (on x0
instead of v when the backbone predicts x0, see ``train_adapter``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..diffusion.schedule import DDIMSchedule
from ..models.vae import latent_mask_from_frames
from ..motion.recover import features_to_joints_torch
from ..motion.skeleton import FEATURE_SLICES, FOOT_LEFT, FOOT_RIGHT, FPS, MAX_FRAMES, MIN_FRAMES
from ..typed_config import TypedConfig
from .data import Batch, ContentSet, StyleSet, pad_batch
from .loop import LoopConfig, train_loop
from .losses import gaussian_kl, masked_mse, masked_smooth_l1, supcon_loss


@dataclass(frozen=True)
class VAETrainConfig(TypedConfig):
    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=1500, lr=2e-4))
    batch_size: int = 32
    style_share: float = 0.25  # fraction of each batch drawn from the (seen) style clips
    # Joint-space terms, in metres. The defaults are global positions only (SALAD-style; the first shipped bundle); the
    # shipped recipe "embedded" weights root-relative positions and feet instead (see training/recipe.py).
    joint_weight: float = 0.0  # L1 on root-relative joint positions
    global_weight: float = 2.0  # L1 on global joint positions (the trajectory)
    foot_weight: float = 0.0  # L1 on foot heights and foot velocities (skating shows here)
    # L1 on the root height (feature 3, metres). The feature loss spreads one dim's error over 263 and the
    # joint terms see the pelvis as 1 joint of 22, so without it the VAE decoded every clip's pelvis at
    # the content mean (0.90 m for Neutral, Crouched and Tiptoe alike; docs/fidelity.md).
    root_height_weight: float = 0.0
    # L1 (m) between the clip-mean root-relative joint positions of reconstruction and target: the posture
    # a style holds for the whole clip (a lean, a stance width), which a per-frame loss averages away.
    posture_weight: float = 0.0
    kl_weight: float = 1e-4
    # Frames per training window. The VAE is convolutional (a few frames of receptive field), so short
    # windows lose nothing; with 64 instead of 196 a step is ~3x cheaper and, measured on the embedded
    # mix, a fresh VAE reconstructs Crouched's pelvis height at 0.46 of the corpus effect after 250 steps,
    # where 196-frame windows stay at 0.0-0.04 through 1,500 (docs/fidelity.md).
    window_frames: int = MAX_FRAMES

    def __post_init__(self) -> None:
        if not MIN_FRAMES <= self.window_frames <= MAX_FRAMES or self.window_frames % 4:
            raise ValueError(f"VAETrainConfig.window_frames: expected a multiple of 4 in [{MIN_FRAMES}, {MAX_FRAMES}], "
                             f"found {self.window_frames!r}")


@dataclass(frozen=True)
class TimestepSampling(TypedConfig):
    """Which noise levels a diffusion training step draws: "uniform" over the train steps (DDPM's and SALAD's),
    or "logit_normal", t / (N − 1) = sigmoid(logit_mean + logit_std · n), n ~ N(0, 1) (Esser et al. 2024)."""

    kind: str = "uniform"
    logit_mean: float = 0.0
    logit_std: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("uniform", "logit_normal"):
            raise ValueError(f"TimestepSampling.kind: expected 'uniform' or 'logit_normal', found {self.kind!r}")
        if not self.logit_std > 0:
            raise ValueError(f"TimestepSampling.logit_std: expected > 0, found {self.logit_std!r}")


@dataclass(frozen=True)
class DenoiserTrainConfig(TypedConfig):
    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=3000, lr=2e-4))
    batch_size: int = 32
    style_share: float = 0.25
    text_dropout: float = 0.1  # unconditional rows for classifier-free guidance
    # MDM-style foot-contact term (Tevet et al. 2023, Sec. 3 "geometric losses"): the squared speed (m²/s²) of
    # the ankles and toes of the decoded x̂0 on the frames the target's contact labels mark as planted. The
    # v-loss alone left the stance foot sliding in every sampled walk (docs/fidelity.md, "Foot skating").
    # Counted from ``foot_from_step`` so a recipe can add it to an already trained backbone and still be
    # rerun from scratch to the same result.
    foot_weight: float = 0.0
    foot_from_step: int = 0
    # Per-sample weight of the term: "alpha_bar" scales it by ᾱ_t, the signal share of z_t. At high t the
    # x̂0 is an average over gait phases whose feet move with the root, so an unweighted term mostly
    # teaches "walk slower": 400 steps of it cut walking FSR 0.80 -> 0.58 but the root speed 1.02 -> 0.37
    # m/s (8 walking prompts, docs/fidelity.md). "uniform" is MDM's unweighted form.
    foot_weighting: str = "alpha_bar"
    timesteps: TimestepSampling = field(default_factory=TimestepSampling)

    def __post_init__(self) -> None:
        if self.foot_weighting not in ("alpha_bar", "uniform"):
            raise ValueError(f"DenoiserTrainConfig.foot_weighting: expected 'alpha_bar' or 'uniform', "
                             f"found {self.foot_weighting!r}")


@dataclass(frozen=True)
class AdapterTrainConfig(TypedConfig):
    """Paper defaults: Adam 1e-4, 16 styles × 4 clips, τ 0.07, λ_supcon 1, text dropout 0.1."""

    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=2000, lr=1e-4))
    n_styles: int = 16
    per_style: int = 4
    supcon: bool = True
    supcon_weight: float = 1.0
    temperature: float = 0.07
    text_dropout: float = 0.1
    # Prior preservation (as DreamBooth's, Ruiz et al. 2023): ``prior_clips`` content clips per step, each under the
    # reference embedding of a random style target of the batch, trained towards their own (unstyled) target with
    # weight ``prior_weight``. The style clips are all locomotion, so without it a style pulls every prompt towards
    # walking (stylized R-Precision 0.72x the backbone's, docs/fidelity.md). 0 (the default, the paper's) is off.
    prior_clips: int = 0
    prior_weight: float = 1.0
    # Embedding noise: f_ψ reads normalize(s + style_noise · ε), ε ~ N(0, I), while SupCon reads s itself. SupCon
    # packs each seen style into a tight cluster on the unit sphere, so f_ψ is trained on a few points only and a
    # new style's embedding, which falls between them, meets a function never fitted there. The encoder's embedding
    # of an unseen style still carries its statistics linearly (docs/fidelity.md, "Where an unseen style is lost");
    # the noise asks f_ψ to be smooth around each cluster. 0 (the default, the paper's) is off.
    style_noise: float = 0.0

    def __post_init__(self) -> None:
        if self.style_noise < 0:
            raise ValueError(f"AdapterTrainConfig.style_noise: expected >= 0, found {self.style_noise!r}")


def _tensor(batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(batch.features), torch.from_numpy(batch.mask)


def mixed_batch(rng: np.random.Generator, content: ContentSet, styles: StyleSet | None, size: int, style_share: float,
                text_dropout: float = 0.0, max_frames: int = MAX_FRAMES) -> Batch:
    """Content clips plus a share of style clips (captioned by their content code), each a random
    window of at most ``max_frames``."""
    n_style = int(round(size * style_share)) if styles is not None else 0
    parts = [content.sample(rng, size - n_style, text_dropout, max_frames)]
    if n_style:
        per = 2
        sb = styles.sample(rng, n_styles=max(1, n_style // per), per_style=per, text_dropout=text_dropout,
                           max_frames=max_frames)
        parts.append(sb)
    clips = [b.features[i, :n] for b in parts for i, n in enumerate(b.lengths)]
    texts = [t for b in parts for t in b.texts]
    return pad_batch(clips, texts)


def _denormalize(x: torch.Tensor, mean: np.ndarray, std: np.ndarray) -> torch.Tensor:
    return x * torch.from_numpy(std).to(x) + torch.from_numpy(mean).to(x)


_FOOT_JOINTS = list(FOOT_LEFT + FOOT_RIGHT)
ROOT_HEIGHT = FEATURE_SLICES["root_height"].start


def joint_losses(joints: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Masked L1 errors [B,T,22,3] → (root-relative position, global position, foot height + foot velocity)."""
    m = mask.to(joints)

    def frames(err: torch.Tensor, mk: torch.Tensor) -> torch.Tensor:
        return (err * mk).sum() / mk.sum().clamp_min(1.0)

    rel = ((joints - joints[:, :, :1]) - (target - target[:, :, :1])).abs().sum(-1).mean(-1)
    glob = (joints - target).abs().sum(-1).mean(-1)
    fj, ft = joints[:, :, _FOOT_JOINTS], target[:, :, _FOOT_JOINTS]
    height = (fj[..., 1] - ft[..., 1]).abs().mean(-1)
    vel = ((fj[:, 1:] - fj[:, :-1]) - (ft[:, 1:] - ft[:, :-1])).abs().sum(-1).mean(-1)
    step_mask = m[:, 1:] * m[:, :-1]
    return frames(rel, m), frames(glob, m), frames(height, m) + frames(vel, step_mask)


def root_height_error(recon: torch.Tensor, x: torch.Tensor, mask: torch.Tensor, std: np.ndarray) -> torch.Tensor:
    """Masked mean |Δ root height| in metres between normalised feature tensors ``[B, T, 263]``."""
    m = mask.to(recon)
    err = (recon[..., ROOT_HEIGHT] - x[..., ROOT_HEIGHT]).abs() * float(std[ROOT_HEIGHT])
    return (err * m).sum() / m.sum().clamp_min(1.0)


def posture_error(joints: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean over clips and joints of |Δ clip-mean root-relative position| (m), joints ``[B, T, 22, 3]``."""
    m = mask.to(joints)[:, :, None, None]
    n = m.sum(1).clamp_min(1.0)

    def posture(j: torch.Tensor) -> torch.Tensor:
        return ((j - j[:, :, :1]) * m).sum(1) / n  # [B, 22, 3]

    return (posture(joints) - posture(target)).abs().sum(-1).mean()


def train_vae(vae, content: ContentSet, styles: StyleSet | None, cfg: VAETrainConfig, run_dir: Path,
              log: Callable[[str], None] = print):
    """Reconstruction (smooth L1 on normalised features + L1 on joints and feet) + β·KL."""
    mean, std = content.mean, content.std

    def step(rng: np.random.Generator, _: int) -> dict[str, torch.Tensor]:
        x, mask = _tensor(mixed_batch(rng, content, styles, cfg.batch_size, cfg.style_share,
                                      max_frames=cfg.window_frames))
        recon, mu, logvar = vae(x, mask)
        rec = masked_smooth_l1(recon, x, mask)
        lengths = mask.sum(1)
        joints = features_to_joints_torch(_denormalize(recon, mean, std), lengths)
        target = features_to_joints_torch(_denormalize(x, mean, std), lengths)
        rel, glob, foot = joint_losses(joints, target, mask)
        kl = gaussian_kl(mu, logvar, latent_mask_from_frames(mask))
        root_h = root_height_error(recon, x, mask, std)
        posture = posture_error(joints, target, mask)
        loss = (rec + cfg.joint_weight * rel + cfg.global_weight * glob + cfg.foot_weight * foot
                + cfg.root_height_weight * root_h + cfg.posture_weight * posture + cfg.kl_weight * kl)
        return {"loss": loss, "rec": rec, "joint_m": rel, "global_m": glob, "foot_m": foot, "root_h_m": root_h,
                "posture_m": posture, "kl": kl}

    return train_loop("vae", run_dir, {"vae": vae}, list(vae.parameters()), step, cfg.loop, log)


def _freeze(*modules) -> None:
    for m in modules:
        m.eval()
        for p in m.parameters():
            p.requires_grad_(False)


@torch.no_grad()
def encode_latents(vae, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Encoder mean (never a sample, docs/design.md §4) and the latent frame mask."""
    mu, _ = vae.encode(x, mask)
    return mu, latent_mask_from_frames(mask)


@torch.no_grad()
def latent_statistics(vae, content: ContentSet, batches: int = 40, batch_size: int = 32, seed: int = 1
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel mean and std [7, D] of the VAE's latents (encoder means) over ``batches`` random batches of
    content windows: what :meth:`STVAE.set_latent_stats` standardises by. Deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    latents = []
    for _ in range(batches):
        x, mask = _tensor(content.sample(rng, batch_size, 0.0))
        z, lmask = encode_latents(vae, x, mask)
        latents.append(z[lmask])
    z = torch.cat(latents)
    return z.mean(0), z.std(0)


def diffusion_inputs(schedule: DDIMSchedule, z0: torch.Tensor, rng: np.random.Generator,
                     sampling: "TimestepSampling | None" = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One training draw for clean latents ``z0``: (t [B] from ``sampling``, uniform over the train steps by
    default; z_t; the network's target at (z_t, t): v, or z0 itself for a "sample" schedule)."""
    b = z0.shape[0]
    n = schedule.num_train_steps
    if sampling is None or sampling.kind == "uniform":
        t = torch.from_numpy(rng.integers(0, n, size=b)).long()
    else:  # logit-normal over t / (N - 1) (Esser et al. 2024, Sec. 3.1): more draws at the middle noise levels
        u = 1.0 / (1.0 + np.exp(-(sampling.logit_mean + sampling.logit_std * rng.standard_normal(b))))
        t = torch.from_numpy(np.clip(np.rint(u * (n - 1)), 0, n - 1).astype(np.int64))
    noise = torch.from_numpy(rng.standard_normal(z0.shape).astype(np.float32))
    return t, schedule.add_noise(z0, noise, t), schedule.training_target(z0, noise, t)


_CONTACT_JOINTS = list(FOOT_LEFT + FOOT_RIGHT)  # the order of HumanML3D's four contact channels
CONTACTS = FEATURE_SLICES["contacts"]


def contact_foot_speed(features: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                       mean: np.ndarray, std: np.ndarray, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared speed (m²/s²) of the ankles and toes of ``features`` where ``target``'s contact labels
    say the foot is planted; both are normalised feature tensors ``[B, T, 263]``, ``mask`` their real frames.
    ``weights`` [B] scale each clip's share (the mean stays over every planted frame step)."""
    lengths = mask.sum(1)
    joints = features_to_joints_torch(_denormalize(features, mean, std), lengths)[:, :, _CONTACT_JOINTS]
    contact = (_denormalize(target, mean, std)[:, :-1, CONTACTS] > 0.5).to(joints)
    m = mask.to(joints)
    steps = (m[:, 1:] * m[:, :-1])[..., None] * contact
    speed2 = (joints[:, 1:] - joints[:, :-1]).pow(2).sum(-1) * FPS**2
    per_clip = (speed2 * steps).sum((1, 2))
    if weights is not None:
        per_clip = per_clip * weights.to(per_clip)
    return per_clip.sum() / steps.sum().clamp_min(1.0)


def train_denoiser(denoiser, vae, text_encoder, content: ContentSet, styles: StyleSet | None,
                   cfg: DenoiserTrainConfig, run_dir: Path, schedule: DDIMSchedule | None = None,
                   log: Callable[[str], None] = print):
    """Diffusion loss on VAE latents (MSE to the schedule's ``training_target``: v, or x0 for a "sample"
    denoiser) with text dropout for classifier-free guidance, plus the optional foot-contact term on the
    decoded x̂0."""
    schedule = schedule or DDIMSchedule()
    _freeze(vae)
    mean, std = content.mean, content.std

    def step(rng: np.random.Generator, index: int) -> dict[str, torch.Tensor]:
        batch = mixed_batch(rng, content, styles, cfg.batch_size, cfg.style_share, cfg.text_dropout)
        x, mask = _tensor(batch)
        z0, lmask = encode_latents(vae, x, mask)
        tokens, tmask = text_encoder.encode(batch.texts)
        t, z_t, target = diffusion_inputs(schedule, z0, rng, cfg.timesteps)
        pred = denoiser(z_t, t, tokens, tmask, lmask)
        l_v = masked_mse(pred, target, lmask)
        if not cfg.foot_weight or index < cfg.foot_from_step:
            return {"loss": l_v}
        # The whole padded batch is decoded at once; frames past a clip's end are masked out of the term.
        recon = vae.decode(schedule.predict_x0(z_t, schedule.output_to_v(z_t, pred, t), t))[:, : x.shape[1]]
        weights = schedule.alpha_bar(t) if cfg.foot_weighting == "alpha_bar" else None
        foot = contact_foot_speed(recon, x, mask, mean, std, weights)
        return {"loss": l_v + cfg.foot_weight * foot, "l_v": l_v, "foot_m2s2": foot}

    return train_loop("denoiser", run_dir, {"denoiser": denoiser}, list(denoiser.parameters()), step, cfg.loop, log)


def train_adapter(style_encoder, hyperlora, denoiser, vae, text_encoder, styles: StyleSet, cfg: AdapterTrainConfig,
                  run_dir: Path, schedule: DDIMSchedule | None = None, log: Callable[[str], None] = print,
                  content: ContentSet | None = None):
    """HyperLoRA + style encoder with the backbone frozen: L_vel + λ·SupCon on the reference embeddings.

    L_vel is the paper's v-prediction loss for a v backbone; for an x0 ("sample") backbone it is the same MSE
    on the backbone's own target, x0 (a v-loss would weight x0 errors by 1/σ_t², 1,176x at t = 0).
    With ``cfg.prior_clips`` the loss adds ``prior_weight`` × the same MSE on content clips (from ``content``)
    under the batch's style embeddings."""
    if cfg.prior_clips and content is None:
        raise ValueError(f"train_adapter: AdapterTrainConfig.prior_clips={cfg.prior_clips} needs the content clips "
                         "(content=None)")
    schedule = schedule or DDIMSchedule()
    _freeze(vae, denoiser)

    def stylized_mse(rng: np.random.Generator, batch: Batch, style: torch.Tensor) -> torch.Tensor:
        """The stylized denoiser's MSE on ``batch``'s clips (one style embedding per clip) against its target."""
        x, mask = _tensor(batch)
        z0, lmask = encode_latents(vae, x, mask)
        tokens, tmask = text_encoder.encode(batch.texts)
        t, z_t, target = diffusion_inputs(schedule, z0, rng)
        pred = denoiser(z_t, t, tokens, tmask, lmask, film=hyperlora.stylized_film(style, t, denoiser))
        return masked_mse(pred, target, lmask)

    def step(rng: np.random.Generator, _: int) -> dict[str, torch.Tensor]:
        batch = styles.sample(rng, cfg.n_styles, cfg.per_style, cfg.text_dropout)
        s = style_encoder(*encode_latents(vae, *_tensor(batch.reference)))
        s_film = s
        if cfg.style_noise > 0:  # drawn only when on, so runs without it draw exactly as before
            noise = torch.from_numpy(rng.standard_normal(tuple(s.shape)).astype(np.float32)).to(s)
            s_film = torch.nn.functional.normalize(s + cfg.style_noise * noise, dim=-1)
        l_vel = stylized_mse(rng, batch, s_film)
        out = {"l_vel": l_vel}
        loss = l_vel
        if cfg.supcon:
            l_sup = supcon_loss(s, torch.from_numpy(batch.labels), cfg.temperature)
            loss = loss + cfg.supcon_weight * l_sup
            out["supcon"] = l_sup
        if cfg.prior_clips:
            prior = content.sample(rng, cfg.prior_clips, cfg.text_dropout)
            borrowed = s.index_select(0, torch.from_numpy(rng.integers(0, s.shape[0], size=cfg.prior_clips)))
            l_prior = stylized_mse(rng, prior, borrowed)
            loss = loss + cfg.prior_weight * l_prior
            out["prior"] = l_prior
        out["loss"] = loss
        return out

    params = list(style_encoder.parameters()) + list(hyperlora.parameters())
    modules = {"style_encoder": style_encoder, "hyperlora": hyperlora}
    return train_loop("adapter", run_dir, modules, params, step, cfg.loop, log)
