"""Motion styles as distributions over body parameters, mirroring the style names of 100STYLE.

A style is a set of parameter means that differ from the neutral person's (posture: bends, leans,
knee extension, stance width, foot pitch; rhythm: cadence, stance share, time warp; amplitude: arm
swing, bob, sway, lift; arm mode: what the arms do when the content leaves them free). A clip samples
its parameters around the style's means with a seeded generator, so each style is a distribution:
the spread is each parameter's natural variation plus a share of the style's own deviation.

The parameters act through :mod:`compose` (posture, arms, timing) and the action builders (gait
rhythm and feet), so every style composes with every content. Differences are deliberately large
(a lean is 20 degrees, a crouch lowers the pelvis by a fifth), so a classifier can tell styles apart.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np


@dataclass(frozen=True)
class StyleParams:
    """One clip's body parameters (angles in radians, lengths in metres, scales unitless)."""

    speed: float = 1.0  # scales the action's travel speed
    cadence: float = 1.0  # scales steps per second
    beta: float = 0.0  # added to the share of a gait cycle a foot is planted
    leg_ext: float = 0.955  # hip-ankle distance of the standing leg as a share of leg length
    bob: float = 0.02  # vertical bob of the pelvis per step
    sway: float = 0.025  # lateral sway of the pelvis towards the planted foot
    width: float = 0.20  # distance between the feet across the body
    toe_out: float = 0.12  # outward turn of each foot
    alpha0: float = 0.40  # pitch of a planted foot (toe below ankle)
    heel: float = 0.35  # heel lift before a step
    lift: float = 0.10  # toe clearance of a walking step
    knee_out: float = 0.10  # how far knees point outwards
    spine_pitch: float = 0.05  # forward bend of the spine
    spine_roll: float = 0.0  # lean to the left (> 0) or right
    twist_amp: float = 0.08  # shoulder counter-rotation with the steps
    pelvis_pitch: float = 0.05
    roll_amp: float = 0.04  # pelvis roll with the steps (waddle)
    bank_amp: float = 0.0  # slow side-to-side banking of the whole torso
    neck_pitch: float = 0.0  # head down (> 0) or up
    neck_roll: float = 0.0
    head_bob: float = 0.0  # head nod per step (chicken)
    shrug: float = 0.0  # shoulders up (> 0) or dropped
    collar_fwd: float = 0.0  # shoulders rounded forward (> 0) or pulled back
    arm_swing: float = 0.35  # shoulder swing amplitude while walking
    arm_flex: float = 0.0  # resting forward raise of the arms
    arm_abd: float = 0.12  # resting sideways raise of the arms
    elbow: float = 0.25  # resting elbow bend
    elbow_swing: float = 0.25  # extra elbow bend on the forward swing
    arm_gravity: float = 0.8  # arms hang with gravity (1) or move with the chest (0)
    limp: float = 0.0  # > 0 favours the left leg (left is hurt), < 0 the right
    wobble: float = 0.0  # irregular heading wander
    rate_noise: float = 0.0  # irregular step timing
    jitter: float = 0.0  # irregular foot placement
    tick: float = 0.0  # robot time warp: moves per second (0: none)
    arm_mode: str = "hang"


# Natural person-to-person variation of each parameter (standard deviations).
NATURAL_SPREAD = {
    "speed": 0.08, "cadence": 0.05, "beta": 0.015, "leg_ext": 0.008, "bob": 0.005, "sway": 0.006,
    "width": 0.025, "toe_out": 0.05, "alpha0": 0.04, "heel": 0.05, "lift": 0.012, "knee_out": 0.04,
    "spine_pitch": 0.035, "spine_roll": 0.02, "twist_amp": 0.02, "pelvis_pitch": 0.02, "roll_amp": 0.01,
    "bank_amp": 0.01, "neck_pitch": 0.05, "neck_roll": 0.02, "head_bob": 0.01, "shrug": 0.03,
    "collar_fwd": 0.03, "arm_swing": 0.07, "arm_flex": 0.04, "arm_abd": 0.04, "elbow": 0.07,
    "elbow_swing": 0.05, "arm_gravity": 0.05, "limp": 0.04, "wobble": 0.02, "rate_noise": 0.02,
    "jitter": 0.005, "tick": 0.15,
}
STYLE_SHARE = 0.12  # extra spread: this share of the style's deviation from neutral

# Hard bounds that keep every sample physically sensible.
BOUNDS = {
    "speed": (0.2, 2.0), "cadence": (0.5, 1.8), "beta": (-0.15, 0.15), "leg_ext": (0.68, 0.995),
    "bob": (0.0, 0.12), "sway": (0.0, 0.15), "width": (0.1, 0.75), "toe_out": (-0.1, 0.8),
    "alpha0": (0.2, 1.3), "heel": (0.0, 0.7), "lift": (0.075, 0.45), "knee_out": (-0.1, 1.2),
    "arm_gravity": (0.0, 1.0), "arm_swing": (0.0, 1.2), "elbow": (0.0, 2.2), "elbow_swing": (0.0, 1.0),
    "rate_noise": (0.0, 0.4), "jitter": (0.0, 0.08), "wobble": (0.0, 0.5), "tick": (0.0, 4.0),
    "limp": (-1.0, 1.0),
}

# name -> parameter means that differ from the neutral person.
STYLE_TABLE: dict[str, dict] = {
    "Neutral": {},
    "Crouched": dict(leg_ext=0.74, spine_pitch=0.40, neck_pitch=-0.30, speed=0.7, cadence=0.9, bob=0.01,
                     arm_flex=0.15, elbow=0.6, width=0.26, knee_out=0.2),
    "ArmsAboveHead": dict(arm_mode="above_head", arm_swing=0.06, arm_gravity=0.0, spine_pitch=-0.05),
    "LeanLeft": dict(spine_roll=0.38, neck_roll=0.12, sway=0.04, arm_gravity=1.0),
    "LeanRight": dict(spine_roll=-0.38, neck_roll=-0.12, sway=0.04, arm_gravity=1.0),
    "BentForward": dict(spine_pitch=1.05, neck_pitch=-0.65, leg_ext=0.93, speed=0.75, arm_gravity=1.0,
                        arm_swing=0.15, elbow=0.15),
    "Old": dict(spine_pitch=0.45, neck_pitch=-0.2, leg_ext=0.91, speed=0.5, cadence=0.78, lift=0.08,
                arm_swing=0.1, elbow=0.5, width=0.25, bob=0.006, heel=0.15, twist_amp=0.02),
    "Zombie": dict(arm_mode="zombie", arm_gravity=0.0, arm_swing=0.05, speed=0.55, cadence=0.75,
                   leg_ext=0.985, neck_roll=0.3, neck_pitch=0.15, spine_pitch=0.15, lift=0.08, heel=0.1,
                   rate_noise=0.1),
    "HighKnees": dict(lift=0.36, cadence=0.9, speed=0.8, arm_swing=0.6, elbow=1.3, elbow_swing=0.1,
                      spine_pitch=0.0, heel=0.2, bob=0.03),
    "Stiff": dict(leg_ext=0.995, arm_swing=0.03, elbow=0.05, elbow_swing=0.0, arm_abd=0.04, twist_amp=0.0,
                  roll_amp=0.005, heel=0.05, lift=0.08, bob=0.004, sway=0.012, arm_gravity=0.0,
                  spine_pitch=0.0, pelvis_pitch=0.0),
    "Elated": dict(bob=0.075, leg_ext=0.9, cadence=1.2, speed=1.1, arm_swing=0.7, arm_abd=0.35,
                   spine_pitch=-0.12, neck_pitch=-0.25, lift=0.15, heel=0.5, elbow=0.6),
    "LimpLeft": dict(limp=0.8, speed=0.6, cadence=0.85, bob=0.03, arm_swing=0.2, arm_abd=0.2),
    "LimpRight": dict(limp=-0.8, speed=0.6, cadence=0.85, bob=0.03, arm_swing=0.2, arm_abd=0.2),
    "WideLegs": dict(width=0.62, knee_out=0.8, toe_out=0.35, sway=0.07, leg_ext=0.88, speed=0.8,
                     arm_abd=0.35, roll_amp=0.08),
    "Tiptoe": dict(alpha0=1.15, heel=0.12, speed=0.6, cadence=1.1, width=0.14, arm_abd=0.3, elbow=0.7,
                   arm_flex=0.3, bob=0.01, spine_pitch=0.1, lift=0.09),
    "Robot": dict(tick=2.0, cadence=0.8, arm_mode="robot", arm_gravity=0.0, arm_swing=0.4, elbow_swing=0.0,
                  twist_amp=0.0, roll_amp=0.0, bob=0.0, sway=0.008, leg_ext=0.985, heel=0.05),
    "Drunk": dict(wobble=0.3, rate_noise=0.28, jitter=0.045, sway=0.1, bank_amp=0.18, neck_roll=0.15,
                  arm_swing=0.45, arm_abd=0.3, width=0.3, speed=0.7, cadence=0.85, leg_ext=0.93,
                  arm_gravity=1.0, roll_amp=0.08),
    "Akimbo": dict(arm_mode="akimbo", arm_gravity=0.0, arm_swing=0.0, speed=0.9, collar_fwd=-0.1),
    "ArmsFolded": dict(arm_mode="folded", arm_gravity=0.0, arm_swing=0.0, speed=0.85, twist_amp=0.03),
    "Proud": dict(spine_pitch=-0.24, neck_pitch=-0.28, collar_fwd=-0.3, shrug=0.06, arm_swing=0.45,
                  cadence=0.88, width=0.24, arm_abd=0.22, pelvis_pitch=-0.05),
    "Depressed": dict(spine_pitch=0.35, neck_pitch=0.65, collar_fwd=0.32, shrug=-0.12, arm_swing=0.05,
                      elbow=0.1, speed=0.5, cadence=0.78, lift=0.08, heel=0.15, bob=0.005, arm_gravity=1.0),
    "March": dict(lift=0.28, arm_swing=0.95, elbow=0.05, elbow_swing=0.02, cadence=0.95, speed=0.9,
                  spine_pitch=-0.08, leg_ext=0.985, heel=0.1, arm_gravity=0.3),
    "SwimmingArms": dict(arm_mode="swim", arm_gravity=0.0, speed=0.8, spine_pitch=0.18, twist_amp=0.25),
    "Penguin": dict(width=0.30, toe_out=0.6, cadence=1.45, speed=0.42, roll_amp=0.22, sway=0.1, leg_ext=0.99,
                    arm_mode="penguin", arm_gravity=0.0, arm_swing=0.04, heel=0.05, alpha0=0.35, lift=0.08),
    "Rushed": dict(cadence=1.3, speed=1.5, spine_pitch=0.3, neck_pitch=-0.15, arm_swing=0.6, elbow=1.3,
                   elbow_swing=0.1, lift=0.13, leg_ext=0.94),
    "Aeroplane": dict(arm_mode="aeroplane", arm_gravity=0.0, arm_swing=0.05, bank_amp=0.3, speed=0.9),
    "Chicken": dict(arm_mode="chicken", arm_gravity=0.0, arm_swing=0.0, head_bob=0.35, spine_pitch=0.25,
                    neck_pitch=-0.2, leg_ext=0.9, cadence=1.15, speed=0.7, lift=0.12),
}
STYLE_NAMES = tuple(STYLE_TABLE)
STYLE_LABELS = {name: i for i, name in enumerate(STYLE_NAMES)}
# A fixed quarter of the styles, kept out of training for unseen-style experiments.
UNSEEN_STYLES = ("Chicken", "Drunk", "LeanRight", "Old", "Penguin", "SwimmingArms", "Tiptoe")
# Seen styles that a validation recipe (training.recipe, "embedded-val") also keeps out of training, so a change
# meant to help unseen styles can be chosen on held-out styles without reading the unseen ones. Chosen from this
# table to look like the unseen set (docs/fidelity.md, "Validation styles"; style_distance measures it): the unseen
# set is 3 arm modes of 7, whose nearest seen style is 41-67 away, and 4 hanging-arm styles 17-34 away, one the
# mirror of a seen style. So two arm modes 46-49 away (Robot, Zombie), two hanging-arm styles 22-28 away
# (Depressed, WideLegs) and one mirror (LimpRight; LimpLeft still trains, as LeanLeft does). The first set
# (Aeroplane, Crouched, HighKnees, LimpLeft, Rushed: one arm mode of 5) left two recipes' adapters at chance.
VALIDATION_STYLES = ("Depressed", "LimpRight", "Robot", "WideLegs", "Zombie")

_NEUTRAL = StyleParams()
_NUMERIC = tuple(f.name for f in fields(StyleParams) if f.name != "arm_mode")


def style_mean(name: str) -> StyleParams:
    """The parameter means of style ``name``."""
    if name not in STYLE_TABLE:
        raise KeyError(f"unknown style {name!r}; known: {', '.join(STYLE_NAMES)}")
    return replace(_NEUTRAL, **STYLE_TABLE[name])


def sample_style(name: str, rng: np.random.Generator, spread: float = 1.0) -> StyleParams:
    """One clip's parameters: the style's means plus natural and style-proportional variation."""
    return sample_params(style_mean(name), rng, spread)


def sample_params(mean: StyleParams, rng: np.random.Generator, spread: float = 1.0) -> StyleParams:
    """One clip's parameters around ``mean`` (a table style's or a :mod:`.mixtures` blend's)."""
    draws = rng.standard_normal(len(_NUMERIC))
    values = {}
    for z, key in zip(draws, _NUMERIC):
        mu = getattr(mean, key)
        sd = NATURAL_SPREAD.get(key, 0.0) + STYLE_SHARE * abs(mu - getattr(_NEUTRAL, key))
        if key == "tick" and mu == 0.0:
            sd = 0.0  # only the robot warps time
        v = mu + spread * sd * z
        lo, hi = BOUNDS.get(key, (-np.inf, np.inf))
        values[key] = float(np.clip(v, lo, hi))
    return replace(mean, **values)


# What another arm mode adds to style_distance: more than any two hanging-arm styles' parameters differ, since the arms
# then do something no parameter of the other style describes.
ARM_MODE_DISTANCE = 30.0


def style_distance(a: str, b: str) -> float:
    """How far apart two table styles' means are: the Euclidean distance of their parameters, each in units of its
    natural person-to-person spread, plus ARM_MODE_DISTANCE when their arm modes differ."""
    ma, mb = style_mean(a), style_mean(b)
    d = float(np.sqrt(sum(((getattr(ma, k) - getattr(mb, k)) / NATURAL_SPREAD[k]) ** 2 for k in _NUMERIC)))
    return d + (ARM_MODE_DISTANCE if ma.arm_mode != mb.arm_mode else 0.0)


def nearest_style(name: str, among: list[str] | tuple[str, ...]) -> tuple[str, float]:
    """The style of ``among`` (other than ``name``) nearest to ``name`` by style_distance, and that distance."""
    return min(((m, style_distance(name, m)) for m in among if m != name), key=lambda t: t[1])
