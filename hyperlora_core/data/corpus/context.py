"""What an action builder gets (``ClipContext``) and what it returns (``Motion``), plus timing helpers.

An action describes *content*: where the feet go (``FootPlan``s), the base path of the body, and
additive curves for the root height, the torso and the arm gestures. The style's posture, arm mode
and rhythm are layered on top by :mod:`compose`. Curves are functions of motion time ``ctx.tau``
(seconds), which a style may warp; ``ctx.t_fine`` is a padded fine grid for paths and gait phases.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...motion.skeleton import FPS
from .gait import FootPlan, Trajectory
from .styles import StyleParams

FINE_HZ = 100.0
PAD_S = 3.0  # the fine grid extends this far beyond the clip, so plans never run out


@dataclass
class ClipContext:
    """One clip being built: its generator, sampled style, length and (motion) times."""

    rng: np.random.Generator
    style: StyleParams
    n_frames: int
    tau: np.ndarray  # (T,) motion time of every frame
    params: dict = field(default_factory=dict)  # the action's sampled parameters

    @property
    def duration(self) -> float:
        """Motion time spanned by the clip (seconds)."""
        return float(self.tau[-1] - self.tau[0]) if len(self.tau) > 1 else 1.0 / FPS

    @property
    def t_fine(self) -> np.ndarray:
        lo, hi = float(self.tau[0]) - PAD_S, float(self.tau[-1]) + PAD_S
        return np.linspace(lo, hi, int(round((hi - lo) * FINE_HZ)) + 1)

    def noise(self, t: np.ndarray, freq: float = 0.3, n: int = 3) -> np.ndarray:
        """Smooth random wiggle of unit-ish amplitude: a few sinusoids around ``freq`` Hz."""
        f = freq * self.rng.uniform(0.6, 1.6, n)
        ph = self.rng.uniform(0.0, 2 * np.pi, n)
        amp = self.rng.uniform(0.5, 1.0, n)
        out = (amp[:, None] * np.sin(2 * np.pi * f[:, None] * np.asarray(t)[None] + ph[:, None])).sum(0)
        return out / np.sqrt(0.5 * (amp**2).sum())


@dataclass
class Motion:
    """Content of one clip, before the style's posture is applied (arrays have T rows unless noted).

    ``phase`` is the gait cycle phase at every frame (None for content without stepping), with the
    left foot's mid-stance at ``phase_mid`` (mod 1). ``swing`` scales the style's arm swing (0 when
    standing, 1 walking). ``height`` is added to the pelvis height the style asks for, ``root_off``
    (fwd, left) moves the pelvis off the base path in the heading frame. Torso curves add to the
    style's. ``gesture`` (T, 2, 3) / ``gesture_pole`` are chest-frame wrist targets and elbow
    directions the arms blend towards with weights ``gesture_w`` (T, 2). ``heel`` scales the style's
    heel lift, ``elbow`` bends resting elbows further. ``posture`` in [0, 1] (T,) scales how much of
    the style's torso bend applies (a bow brings its own).
    """

    left: FootPlan
    right: FootPlan
    traj: Trajectory
    n: int
    phase: np.ndarray | None = None
    phase_mid: float = 0.3
    swing: float = 0.0
    running: bool = False
    heel: float = 1.0
    elbow: float = 0.0
    height: np.ndarray = None  # type: ignore[assignment]
    root_off: np.ndarray = None  # type: ignore[assignment]
    spine_pitch: np.ndarray = None  # type: ignore[assignment]
    spine_roll: np.ndarray = None  # type: ignore[assignment]
    spine_twist: np.ndarray = None  # type: ignore[assignment]
    neck_pitch: np.ndarray = None  # type: ignore[assignment]
    neck_roll: np.ndarray = None  # type: ignore[assignment]
    neck_twist: np.ndarray = None  # type: ignore[assignment]
    gesture: np.ndarray = None  # type: ignore[assignment]
    gesture_pole: np.ndarray = None  # type: ignore[assignment]
    gesture_w: np.ndarray = None  # type: ignore[assignment]
    posture: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = self.n
        for name in ("height", "spine_pitch", "spine_roll", "spine_twist", "neck_pitch", "neck_roll", "neck_twist"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(n))
        if self.root_off is None:
            self.root_off = np.zeros((n, 2))
        if self.gesture is None:
            self.gesture = np.zeros((n, 2, 3))
        if self.gesture_pole is None:
            self.gesture_pole = np.tile(np.array([0.0, 0.0, -1.0]), (n, 2, 1))
        if self.gesture_w is None:
            self.gesture_w = np.zeros((n, 2))
        if self.posture is None:
            self.posture = np.ones(n)


def window(tau: np.ndarray, start: float, rise: float, hold: float, fall: float) -> np.ndarray:
    """0 -> 1 -> 0 envelope: rises over ``rise`` s from ``start``, holds ``hold`` s, falls over ``fall`` s."""
    up = np.clip((tau - start) / max(rise, 1e-6), 0.0, 1.0)
    down = np.clip((tau - start - rise - hold) / max(fall, 1e-6), 0.0, 1.0)
    up = up * up * (3 - 2 * up)
    down = down * down * (3 - 2 * down)
    return up * (1.0 - down)


def repeats(duration: float, period: float, lead: float, rng: np.random.Generator,
            max_count: int = 6) -> tuple[np.ndarray, float]:
    """Start times of as many ``period``-long repetitions as fit after ``lead`` s, with a random gap."""
    count = int(np.clip((duration - lead) // period, 1, max_count))
    gap = max(duration - lead - count * period, 0.0) / max(count, 1)
    starts = lead + np.arange(count) * (period + gap) + rng.uniform(0.0, 0.5) * gap
    return starts, period


@dataclass(frozen=True)
class ActionSpec:
    """One kind of content: how to draw its parameters and build its ``Motion``.

    ``code`` is the 100STYLE content code the action stands in for ("" when none), ``frames`` the
    range of clip lengths (joint frames at 20 fps) it is drawn with for the HumanML3D-layout corpus:
    within 41..196, so the features (one frame fewer) keep the 40 frames readers ask for.
    """

    name: str
    sample: object  # Callable[[np.random.Generator], dict]
    build: object  # Callable[[ClipContext], Motion]
    frames: tuple[int, int] = (60, 196)
    code: str = ""
