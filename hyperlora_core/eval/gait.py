"""The gait probe: do sampled walks plant their feet? (docs/fidelity.md, "Foot skating").

Unstylized samples of a few locomotion prompts, measured in the joints the way an animator would see a
skating walk: the foot-skating ratio (:func:`~hyperlora_core.motion.metrics.foot_skating_ratio`), the
root's planar speed (a shuffle that does not skate is not a walk either), the stance foot's speed (the
slower foot's planar speed on frame steps where it is below the contact height), how high the toes
lift, and the plant ratio: while a toe is on the ground, how fast it moves backwards relative to the
pelvis along the direction of travel, as a fraction of the pelvis's speed (1 = planted: the body passes
over the foot; 0 = the foot is carried along with the body). The corpus's own walks of the same contents
are measured alongside, as the reference, and so are the same walks decoded from their VAE latents averaged
with the latents ``phase_shift`` latent frames later (about half a gait cycle): what a denoiser that averages
over the gait phase would produce.

Two more measurements locate where in the reverse process a gait is lost (docs/fidelity.md, "Where the gait
is lost"): the **latent spectrum** (power per temporal frequency of the latents, summed over joints and
channels; a real walk's sits in the gait band, a sequence that keeps its initial noise is flat), and
**renoising** (SDEdit): the real walks' latents noised to the level of sampler step k and denoised back under
their captions, for several k. A denoiser that keeps the gait from step k but not from step k − 3 loses it
between those noise levels.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from ..diffusion import SamplerConfig, generate
from ..diffusion.constraints import decode_latents
from ..diffusion.generate import encode_texts, encode_motion, make_sampler
from ..motion.recover import features_to_joints
from ..motion.metrics import SKATE_HEIGHT, foot_skating_ratio
from ..motion.skeleton import FEET, FPS

__all__ = ["GaitConfig", "WALK_PROMPTS", "HIGH_BAND", "PEAK_BINS", "gait_statistics", "plant_ratio", "latent_spectrum",
           "spectrum_statistics", "renoised", "run_gait_probe", "gait_markdown"]

# Captions of the corpus's locomotion contents (data/corpus/captions.py), one per clip.
WALK_PROMPTS = ("a person walks forward.", "a person walks in a circle.", "a person jogs forward.",
                "a person walks backwards.", "a person runs forward.", "a person sidesteps to the left.",
                "a person walks forward slowly.", "a person walks forward and turns around.")
# Temporal frequencies in cycles per latent frame (4 frames, 0.2 s at 20 fps). The corpus's walks and runs put their
# power below 0.3 (1.5 gait cycles per second; walks peak at ~0.175), in a few bins: a clip's strongest PEAK_BINS
# hold most of it. Latents that keep their initial noise spread it evenly, also above HIGH_BAND.
HIGH_BAND = 0.3
PEAK_BINS = 3
_TOES = list(FEET)  # the joints the skating ratio watches (the toes)
_CONTACT = SKATE_HEIGHT


@dataclass(frozen=True)
class GaitConfig:
    prompts: tuple[str, ...] = WALK_PROMPTS
    frames: int = 160
    steps: int = 20
    w_texts: tuple[float, ...] = (3.0, 1.0)  # the shipped CFG weight, and none
    seed: int = 0
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    phase_shift: int = 2  # latent frames (4 feature frames each) for the phase-averaged reference row
    renoise_steps: tuple[int, ...] = (0, 3, 6, 9, 12, 15)  # sampler steps the real walks are renoised to


def gait_statistics(joints: np.ndarray, fps: float = FPS) -> dict[str, float]:
    """Per clip (T, 22, 3): skating ratio, mean root planar speed (m/s), median stance-foot speed (m/s; NaN
    without a grounded frame step), the 95th percentile of toe height (m) and the plant ratio."""
    j = np.asarray(joints, dtype=np.float64)
    root = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=1) * fps
    toes = j[:, _TOES]
    speed = np.linalg.norm(np.diff(toes[:, :, [0, 2]], axis=0), axis=2) * fps  # [T-1, 2]
    grounded = (toes[1:, :, 1] < _CONTACT) & (toes[:-1, :, 1] < _CONTACT)
    stance = np.where(grounded, speed, np.inf).min(axis=1)
    stance = stance[np.isfinite(stance)]
    return {"fsr": foot_skating_ratio(j, fps), "root_speed": float(root.mean()),
            "stance_speed": float(np.median(stance)) if stance.size else float("nan"),
            "toe_height_p95": float(np.percentile(toes[:, :, 1], 95)), "plant_ratio": plant_ratio(j, fps)}


def plant_ratio(joints: np.ndarray, fps: float = FPS, min_speed: float = 0.2) -> float:
    """Median, over frames where a toe is below the contact height and the pelvis moves faster than
    ``min_speed`` m/s, of the toe's backward speed relative to the pelvis along the pelvis's direction of
    travel divided by the pelvis's speed; NaN without such a frame."""
    j = np.asarray(joints, dtype=np.float64)
    root = j[:, 0, [0, 2]]
    vel = np.gradient(root, axis=0) * fps
    speed = np.linalg.norm(vel, axis=1)
    heading = vel / np.maximum(speed[:, None], 1e-9)
    along = ((j[:, _TOES][:, :, [0, 2]] - root[:, None]) * heading[:, None]).sum(-1)  # [T, 2]
    backward = -np.gradient(along, axis=0) * fps
    use = (j[:, _TOES, 1] < _CONTACT) & (speed[:, None] > min_speed)
    if not use.any():
        return float("nan")
    return float(np.median((backward / np.maximum(speed[:, None], 1e-9))[use]))


def latent_spectrum(latents: torch.Tensor) -> np.ndarray:
    """Per clip, the power per temporal frequency (``rfft`` bin k = k / T' cycles per latent frame) of latents
    ``[N, T', J, D]`` of one length, each channel's temporal mean removed, summed over joints and channels:
    ``[N, T' // 2 + 1]``."""
    z = torch.as_tensor(latents, dtype=torch.float64)
    z = z - z.mean(1, keepdim=True)
    return (torch.fft.rfft(z, dim=1).abs() ** 2).sum((2, 3)).numpy()


def spectrum_statistics(spectra: np.ndarray, latent_frames: int) -> dict[str, float]:
    """Medians over clips (``spectra [N, F]``) of the share of the non-constant power held by the clip's
    :data:`PEAK_BINS` strongest bins (a walk's rhythm: near 1; white noise: about PEAK_BINS / F) and of the mean
    power per bin above :data:`HIGH_BAND`."""
    spectra = np.asarray(spectra, dtype=np.float64)
    freq = np.arange(spectra.shape[1]) / latent_frames
    ac = spectra[:, 1:]
    peak = np.sort(ac, axis=1)[:, -PEAK_BINS:].sum(1) / np.maximum(ac.sum(1), 1e-12)
    return {"peak_share": float(np.median(peak)), "high_band_power_per_bin": float(np.median(spectra[:, freq > HIGH_BAND].mean(1)))}


@torch.no_grad()
def renoised(bundle, walks: Sequence[np.ndarray], captions: Sequence[str], start_step: int,
             sampler_cfg: SamplerConfig, seed: int = 0) -> tuple[list[np.ndarray], torch.Tensor]:
    """SDEdit of real walks: each walk's VAE latent noised to the level of sampler step ``start_step`` (noise
    seeded by ``seed + i``), denoised back by the sampler from that step under ``captions``, unstylized.
    Returns the joints and the final latents; walks must share one length (a multiple of 4 frames)."""
    if len(captions) != len(walks):
        raise ValueError(f"renoised: {len(captions)} captions for {len(walks)} walks")
    z0, lat_len = encode_motion(bundle, walks, what="walk")
    sampler = make_sampler(bundle, sampler_cfg)
    t = int(sampler.timesteps[start_step])
    noise = torch.stack([torch.randn(z0.shape[1:], generator=torch.Generator().manual_seed(seed + i))
                         for i in range(len(walks))]).to(z0)
    z_t = sampler.schedule.add_noise(z0, noise, t)
    tok, tmask, u_tok, u_mask = encode_texts(bundle, list(captions))
    mask = torch.ones(z0.shape[:2], dtype=torch.bool)
    z = sampler.sample(z_t, mask, tok, tmask, u_tok, u_mask, start_step=start_step).z0
    feats = bundle.denormalize(decode_latents(bundle.vae, z, lat_len))
    return [features_to_joints(f.cpu().numpy()) for f in feats], z


def _summary(per_clip: Sequence[dict[str, float]], latents: torch.Tensor | None = None) -> dict:
    keys = ("fsr", "root_speed", "stance_speed", "toe_height_p95", "plant_ratio")
    out = {f"{k}_median": float(np.nanmedian([c[k] for c in per_clip])) for k in keys}
    out["fsr_mean"] = float(np.mean([c["fsr"] for c in per_clip]))
    if latents is not None:
        out.update(spectrum_statistics(latent_spectrum(latents), latents.shape[1]))
    out["clips"] = [{k: round(float(c[k]), 4) for k in keys} for c in per_clip]
    return out


@torch.no_grad()
def phase_averaged(bundle, walks: Sequence[np.ndarray], shift: int) -> list[np.ndarray]:
    """Joints of each walk (denormalised (T, 263) features) decoded from the mean of its VAE latent and the
    same latent ``shift`` frames later; the first ``shift`` latent frames, which wrap around, are cut."""
    z, lat_len = encode_motion(bundle, walks, what="walk")
    mixed = 0.5 * (z + torch.roll(z, shift, dims=1))
    feats = bundle.denormalize(decode_latents(bundle.vae, mixed, lat_len))
    return [features_to_joints(f[4 * shift: 4 * int(n)].cpu().numpy()) for f, n in zip(feats, lat_len)]


def run_gait_probe(bundle, cfg: GaitConfig = GaitConfig(), real_walks: Sequence[np.ndarray] = (),
                   real_captions: Sequence[str] = (), log: Callable[[str], None] = print) -> dict:
    """Sample every prompt once per CFG weight (seeds ``seed..seed+n-1``) and measure the gait.

    ``real_walks`` are denormalised (T, 263) feature arrays of corpus walks, measured as the reference, and
    phase-averaged through the bundle's VAE; with ``real_captions`` (one per walk) the walks at least
    ``cfg.frames`` long are also renoised to each of ``cfg.renoise_steps`` and denoised back without CFG."""
    n = len(cfg.prompts)
    report: dict = {"prompts": list(cfg.prompts), "frames": cfg.frames, "steps": cfg.steps,
                    "foot_lambda": cfg.sampler.foot_lambda, "rows": {}}

    def record(name: str, row: dict) -> None:
        report["rows"][name] = row
        log(f"gait, {name}: FSR {row['fsr_mean']:.3f}, root speed {row['root_speed_median']:.2f} m/s, "
            f"stance foot {row['stance_speed_median']:.2f} m/s, toe height p95 {row['toe_height_p95_median']:.3f} m, "
            f"plant ratio {row['plant_ratio_median']:.2f}"
            + (f", spectral peak share {row['peak_share']:.2f}" if "peak_share" in row else ""))

    for w in cfg.w_texts:
        sampler = dataclasses.replace(cfg.sampler, steps=cfg.steps, w_text=float(w))
        res = generate(bundle, list(cfg.prompts), None, [cfg.frames] * n, list(range(cfg.seed, cfg.seed + n)), sampler)
        record(f"w_text {w:g}", _summary([gait_statistics(j) for j in res.joints], torch.from_numpy(np.stack(res.latents))))
    if not len(real_walks):
        return report
    long = [i for i, f in enumerate(real_walks) if len(f) >= cfg.frames]
    cut = [np.asarray(real_walks[i])[: cfg.frames] for i in long]
    z_real = encode_motion(bundle, cut, what="walk")[0] if cut else None
    record("real walks", _summary([gait_statistics(features_to_joints(f)) for f in real_walks]))
    if z_real is not None:
        report["rows"]["real walks"].update(spectrum_statistics(latent_spectrum(z_real), z_real.shape[1]))
    record(f"real walks, phase-averaged latents (shift {cfg.phase_shift})",
           _summary([gait_statistics(j) for j in phase_averaged(bundle, real_walks, cfg.phase_shift)]))
    if len(real_captions) and cut:
        if len(real_captions) != len(real_walks):
            raise ValueError(f"run_gait_probe: {len(real_captions)} captions for {len(real_walks)} walks")
        plain = dataclasses.replace(cfg.sampler, steps=cfg.steps, w_text=1.0)
        levels = make_sampler(bundle, plain).timesteps.tolist()
        # A sampler of K steps has levels 0..K-1; the default levels assume 20 and are skipped past K, saying so.
        skipped = [k for k in cfg.renoise_steps if not 0 <= k < len(levels)]
        if skipped:
            report["renoise_skipped"] = skipped
            log(f"gait: renoise steps {', '.join(map(str, skipped))} skipped: the sampler has {len(levels)} steps")
        for k in (k for k in cfg.renoise_steps if 0 <= k < len(levels)):
            joints, z = renoised(bundle, cut, [real_captions[i] for i in long], k, plain, cfg.seed)
            record(f"real walks renoised to step {k} (t = {levels[k]}), no CFG",
                   _summary([gait_statistics(j) for j in joints], z))
    return report


def gait_markdown(report: dict) -> str:
    lines = [f"Gait probe: {len(report['prompts'])} locomotion prompts, {report['frames']} frames, "
             f"{report['steps']} DDIM steps, unstylized"
             + (f", foot-contact guidance λ {report['foot_lambda']:g} on every sampled row"
                if report.get("foot_lambda") else "")
             + " (medians over clips; FSR also as the mean).", "",
             "| row | FSR mean | FSR median | root speed (m/s) | stance-foot speed (m/s) | toe height p95 (m) | plant ratio "
             "| spectral peak share | high-band power per bin |",
             "|---|---|---|---|---|---|---|---|---|"]

    def cell(r: dict, key: str, fmt: str) -> str:
        return format(r[key], fmt) if key in r else "—"

    for name, r in report["rows"].items():
        lines.append(f"| {name} | {r['fsr_mean']:.3f} | {r['fsr_median']:.3f} | {r['root_speed_median']:.2f} | "
                     f"{r['stance_speed_median']:.2f} | {r['toe_height_p95_median']:.3f} | {r['plant_ratio_median']:.2f} "
                     f"| {cell(r, 'peak_share', '.2f')} | {cell(r, 'high_band_power_per_bin', '.0f')} |")
    lines += ["", f"Latent spectra per clip of {report['frames']} frames, summed over joints and channels (medians over "
              f"clips): the share of the power in the clip's {PEAK_BINS} strongest temporal frequencies, and the mean "
              f"power per frequency above {HIGH_BAND} cycles per latent frame (4 frames)."]
    return "\n".join(lines) + "\n"
