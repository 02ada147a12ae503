"""Arm targets: the style's resting arm mode and swing, and the gesture poses actions blend in.

An arm pose is a wrist target relative to the shoulder plus an elbow direction, both in the chest
frame; :func:`kinematics.assemble` reaches it with two-bone IK. Poses built from joint angles
(``from_angles``: forward raise, sideways raise, elbow bend) are reached exactly; explicit targets
(hands on hips, folded arms) let the elbow find its own place. Left is side 0, right side 1.
"""
from __future__ import annotations

import numpy as np

from .kinematics import FOREARM, SIDE_SIGN, UPPER_ARM, apply, rot_x, rot_z
from .styles import StyleParams

_DOWN = np.array([0.0, -1.0, 0.0])
_BACK = np.array([0.0, 0.0, -1.0])


def from_angles(side: int, flex, abd, elbow) -> tuple[np.ndarray, np.ndarray]:
    """Wrist target and elbow pole (..., 3) for a shoulder raise forward (``flex``) and sideways
    (``abd``) and an elbow bend (``elbow``), all in radians, broadcasting over frames."""
    flex, abd, elbow = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (flex, abd, elbow)))
    shoulder = rot_x(-flex) @ rot_z(SIDE_SIGN[side] * abd)
    upper = apply(shoulder, _DOWN)
    fore = apply(shoulder @ rot_x(-elbow), _DOWN)
    return UPPER_ARM[side] * upper + FOREARM[side] * fore, apply(shoulder, _BACK)


def explicit(side: int, target, pole, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A target given for the left arm (x mirrored for the right), repeated over ``n`` frames."""
    mirror = np.array([SIDE_SIGN[side], 1.0, 1.0])
    t = np.broadcast_to(np.asarray(target, dtype=np.float64) * mirror, (n, 3)).copy()
    p = np.broadcast_to(np.asarray(pole, dtype=np.float64) * mirror, (n, 3)).copy()
    return t, p


# Fixed arm modes, for the left arm: (flex, abd, elbow) angles, or ("target", wrist, pole).
_ANGLE_MODES = {
    "above_head": (2.85, 0.22, 0.15),
    "zombie": (1.5, 0.06, 0.08),
    "robot": (0.2, 0.1, 1.55),
    "penguin": (0.0, 0.5, 0.0),
    "aeroplane": (0.0, 1.52, 0.05),
}
_TARGET_MODES = {
    "akimbo": ((-0.05, -0.38, 0.03), (1.0, 0.1, -0.5)),
    "folded": ((-0.31, -0.15, 0.20), (0.6, -1.0, 0.1)),
    "chicken": ((-0.03, -0.14, 0.10), (1.0, -0.3, -0.3)),
}


def style_arms(style: StyleParams, phase: np.ndarray, swing: float, tau: np.ndarray, elbow_extra: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2, 3) wrist targets and elbow poles of the style's arm mode, swinging with the gait phase.

    The left arm swings back when the left foot lands (phase 0), the right arm forward, as in walking.
    ``elbow_extra`` bends resting elbows further (runners carry their forearms up).
    """
    n = len(phase)
    cyc = np.cos(2 * np.pi * phase)
    targets = np.zeros((n, 2, 3))
    poles = np.zeros((n, 2, 3))
    mode = style.arm_mode
    for side in (0, 1):
        sgn = -1.0 if side == 0 else 1.0
        sw = sgn * style.arm_swing * swing * cyc
        forward = np.maximum(sw, 0.0) / max(style.arm_swing, 1e-3)
        if mode in _ANGLE_MODES:
            flex, abd, elbow = _ANGLE_MODES[mode]
            t, p = from_angles(side, flex + sw, abd + 0.0 * sw, elbow + style.elbow_swing * forward)
        elif mode == "swim":
            # Windmill: each arm circles forward once per gait cycle (or at 0.7 Hz when standing),
            # the two arms half a turn apart.
            turn = 2 * np.pi * (phase if swing > 0 else 0.7 * tau) + np.pi * side
            t, p = from_angles(side, turn, 0.28, 0.25 + 0.15 * np.cos(turn))
        elif mode in _TARGET_MODES:
            target, pole = _TARGET_MODES[mode]
            t, p = explicit(side, target, pole, n)
            if mode == "chicken":
                flap = np.sin(2 * np.pi * (2.0 * phase if swing > 0 else 2.2 * tau))
                p = p + np.array([0.0, 0.9, 0.0]) * flap[:, None]
            t = t + np.array([0.0, 0.0, 0.04]) * sw[:, None]
        else:  # "hang"
            t, p = from_angles(side, style.arm_flex + sw, style.arm_abd,
                               style.elbow + elbow_extra + style.elbow_swing * forward)
        targets[:, side], poles[:, side] = t, p
    return targets, poles


def blend(base: tuple[np.ndarray, np.ndarray], gesture: np.ndarray, pole: np.ndarray, w: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Move each arm from its base pose towards the gesture pose by weight ``w`` (T, 2)."""
    w = w[..., None]
    return (1 - w) * base[0] + w * gesture, (1 - w) * base[1] + w * pole
