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
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from ..diffusion import SamplerConfig, generate
from ..diffusion.constraints import decode_latents
from ..diffusion.generate import encode_motion
from ..motion.recover import features_to_joints
from ..motion.metrics import SKATE_HEIGHT, foot_skating_ratio
from ..motion.skeleton import FEET, FPS

__all__ = ["GaitConfig", "WALK_PROMPTS", "gait_statistics", "plant_ratio", "run_gait_probe", "gait_markdown"]

# Captions of the corpus's locomotion contents (data/corpus/captions.py), one per clip.
WALK_PROMPTS = ("a person walks forward.", "a person walks in a circle.", "a person jogs forward.",
                "a person walks backwards.", "a person runs forward.", "a person sidesteps to the left.",
                "a person walks forward slowly.", "a person walks forward and turns around.")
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


def _summary(per_clip: Sequence[dict[str, float]]) -> dict:
    keys = ("fsr", "root_speed", "stance_speed", "toe_height_p95", "plant_ratio")
    out = {f"{k}_median": float(np.nanmedian([c[k] for c in per_clip])) for k in keys}
    out["fsr_mean"] = float(np.mean([c["fsr"] for c in per_clip]))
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
                   log: Callable[[str], None] = print) -> dict:
    """Sample every prompt once per CFG weight (seeds ``seed..seed+n-1``) and measure the gait.

    ``real_walks`` are denormalised (T, 263) feature arrays of corpus walks, measured as the reference, and
    phase-averaged through the bundle's VAE."""
    n = len(cfg.prompts)
    report: dict = {"prompts": list(cfg.prompts), "frames": cfg.frames, "steps": cfg.steps, "rows": {}}
    for w in cfg.w_texts:
        sampler = dataclasses.replace(cfg.sampler, steps=cfg.steps, w_text=float(w))
        res = generate(bundle, list(cfg.prompts), None, [cfg.frames] * n, list(range(cfg.seed, cfg.seed + n)), sampler)
        row = _summary([gait_statistics(j) for j in res.joints])
        report["rows"][f"w_text {w:g}"] = row
        log(f"gait, w_text {w:g}: FSR {row['fsr_mean']:.3f}, root speed {row['root_speed_median']:.2f} m/s, "
            f"stance foot {row['stance_speed_median']:.2f} m/s, toe height p95 {row['toe_height_p95_median']:.3f} m, "
            f"plant ratio {row['plant_ratio_median']:.2f}")
    if len(real_walks):
        report["rows"]["real walks"] = _summary([gait_statistics(features_to_joints(f)) for f in real_walks])
        report["rows"][f"real walks, phase-averaged latents (shift {cfg.phase_shift})"] = _summary(
            [gait_statistics(j) for j in phase_averaged(bundle, real_walks, cfg.phase_shift)])
    return report


def gait_markdown(report: dict) -> str:
    lines = [f"Gait probe: {len(report['prompts'])} locomotion prompts, {report['frames']} frames, "
             f"{report['steps']} DDIM steps, unstylized (medians over clips; FSR also as the mean).", "",
             "| row | FSR mean | FSR median | root speed (m/s) | stance-foot speed (m/s) | toe height p95 (m) | plant ratio |",
             "|---|---|---|---|---|---|---|"]
    for name, r in report["rows"].items():
        lines.append(f"| {name} | {r['fsr_mean']:.3f} | {r['fsr_median']:.3f} | {r['root_speed_median']:.2f} | "
                     f"{r['stance_speed_median']:.2f} | {r['toe_height_p95_median']:.3f} | {r['plant_ratio_median']:.2f} |")
    return "\n".join(lines) + "\n"
