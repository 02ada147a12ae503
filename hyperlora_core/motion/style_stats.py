"""Physical style statistics of a clip, computed from its joints alone (docs/fidelity.md).

A learned judge (a classifier, an embedding cosine) can score a clip well while its posture is wrong;
these cannot. Each statistic is a scalar per clip, in metres, degrees or steps per second, measured in
the body's own frame (``across`` = left hip minus right hip on the ground plane, ``forward`` =
``across × up``), so a statistic does not depend on where or which way the person walks.

Each style of the embedded corpus has the statistic that defines it (:data:`STYLE_STATISTIC`); the
style ladder reports, per rung, the generated effect against Neutral divided by the corpus's own.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .skeleton import FPS, JOINT_INDEX

__all__ = ["STATISTICS", "STYLE_STATISTIC", "style_statistics", "cadence", "body_frame"]

_UP = np.array([0.0, 1.0, 0.0])
_J = JOINT_INDEX


def _check(joints: np.ndarray) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3) or j.shape[0] < 2:
        raise ValueError(f"style statistics: expected joints [T >= 2, 22, 3], found {tuple(j.shape)}")
    return j


def body_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame unit ``across`` (towards the left hip) and ``forward`` vectors on the ground plane."""
    j = _check(joints)
    across = j[:, _J["L_hip"]] - j[:, _J["R_hip"]]
    across[:, 1] = 0.0
    across /= np.linalg.norm(across, axis=1, keepdims=True).clip(min=1e-8)
    forward = np.cross(across, _UP)
    return across, forward


def pelvis_height(joints: np.ndarray) -> float:
    return float(_check(joints)[:, _J["pelvis"], 1].mean())


def wrist_above_head(joints: np.ndarray) -> float:
    """Mean over frames of the higher wrist's height minus the head's (m)."""
    j = _check(joints)
    wrists = np.maximum(j[:, _J["L_wrist"], 1], j[:, _J["R_wrist"], 1])
    return float((wrists - j[:, _J["head"], 1]).mean())


def arms_forward(joints: np.ndarray) -> float:
    """Mean forward distance of both wrists ahead of the shoulder midpoint (m)."""
    j = _check(joints)
    _, fwd = body_frame(j)
    mid = 0.5 * (j[:, _J["L_shoulder"]] + j[:, _J["R_shoulder"]])
    d = [((j[:, _J[w]] - mid) * fwd).sum(-1) for w in ("L_wrist", "R_wrist")]
    return float(np.mean(d))


def _trunk_angle(joints: np.ndarray, axis: str) -> float:
    j = _check(joints)
    across, fwd = body_frame(j)
    spine = j[:, _J["neck"]] - j[:, _J["pelvis"]]
    side = (spine * {"across": across, "forward": fwd}[axis]).sum(-1)
    return float(np.degrees(np.arctan2(side, spine[:, 1])).mean())


def trunk_lean(joints: np.ndarray) -> float:
    """Lateral trunk lean (deg), > 0 towards the left: pelvis→neck against the vertical, across the body."""
    return _trunk_angle(joints, "across")


def forward_bend(joints: np.ndarray) -> float:
    """Forward trunk bend (deg): pelvis→neck against the vertical, in the walking direction."""
    return _trunk_angle(joints, "forward")


def stance_width(joints: np.ndarray) -> float:
    """Mean distance between the ankles across the body (m)."""
    j = _check(joints)
    across, _ = body_frame(j)
    return float(np.abs(((j[:, _J["L_ankle"]] - j[:, _J["R_ankle"]]) * across).sum(-1)).mean())


def knee_height(joints: np.ndarray) -> float:
    """Mean over frames of the higher knee's height above the lower ankle (m): high knees, marching."""
    j = _check(joints)
    knee = np.maximum(j[:, _J["L_knee"], 1], j[:, _J["R_knee"], 1])
    ankle = np.minimum(j[:, _J["L_ankle"], 1], j[:, _J["R_ankle"], 1])
    return float((knee - ankle).mean())


def arm_span(joints: np.ndarray) -> float:
    """Mean distance between the wrists across the body (m): arms spread (aeroplane)."""
    j = _check(joints)
    across, _ = body_frame(j)
    return float(np.abs(((j[:, _J["L_wrist"]] - j[:, _J["R_wrist"]]) * across).sum(-1)).mean())


def cadence(joints: np.ndarray, fps: float = FPS, hysteresis: float = 0.01) -> float:
    """Steps per second: sign changes of the left-minus-right foot height (one per step), counted
    with ``hysteresis`` metres so tremor is no step; 0 for a clip without alternating feet."""
    j = _check(joints)
    h = j[:, _J["L_foot"], 1] - j[:, _J["R_foot"], 1]
    if len(h) >= 3:
        h = np.convolve(h, np.ones(3) / 3.0, mode="same")
    h = h - np.median(h)
    state, changes = 0, 0
    for v in h:
        s = 1 if v > hysteresis else (-1 if v < -hysteresis else 0)
        if s and s != state:
            changes += state != 0
            state = s
    return float(changes / (len(h) / fps))


STATISTICS: dict[str, tuple[Callable[[np.ndarray], float], str]] = {
    "pelvis_height": (pelvis_height, "m"),
    "wrist_above_head": (wrist_above_head, "m"),
    "arms_forward": (arms_forward, "m"),
    "trunk_lean": (trunk_lean, "deg"),
    "forward_bend": (forward_bend, "deg"),
    "stance_width": (stance_width, "m"),
    "knee_height": (knee_height, "m"),
    "arm_span": (arm_span, "m"),
    "cadence": (cadence, "steps/s"),
}

# The statistic that defines each style of the embedded corpus (data/corpus/styles.py), one per family:
# posture (pelvis, trunk), arm pose, leg pose and rhythm. Seen and unseen styles are both listed.
STYLE_STATISTIC: dict[str, str] = {
    "Crouched": "pelvis_height", "Tiptoe": "pelvis_height",
    "ArmsAboveHead": "wrist_above_head",
    "Zombie": "arms_forward",
    "LeanLeft": "trunk_lean", "LeanRight": "trunk_lean",
    "BentForward": "forward_bend", "Depressed": "forward_bend",
    "WideLegs": "stance_width",
    "HighKnees": "knee_height",
    "Aeroplane": "arm_span",
    "Rushed": "cadence", "Old": "cadence", "Penguin": "cadence",
}


def style_statistics(joints: np.ndarray, names: tuple[str, ...] | None = None) -> dict[str, float]:
    """Every statistic (or those in ``names``) of one clip ``[T, 22, 3]``."""
    keys = names or tuple(STATISTICS)
    return {k: STATISTICS[k][0](joints) for k in keys}
