"""Content that does not travel by stepping: standing, arm gestures, kicks, squats, bows and jumps.

Feet come from explicit plans (``gait.standing_plan`` / ``gait.plan_from_events``): planted for the
whole clip, or lifted for a kick, or both off the floor between a take-off and a landing for a jump.
Everything else is an envelope in motion time (``context.window``) on the pelvis height, the torso,
or an arm gesture the style's arms blend into. Repetition counts follow the clip length.
"""
from __future__ import annotations

import numpy as np

from .arms import explicit, from_angles
from .context import ActionSpec, ClipContext, Motion, repeats, window
from .gait import FAR, FootPlan, Trajectory, plan_from_events, smootherstep, standing_plan
from .kinematics import FOOT, SIDE_SIGN

G = 9.81


def _still(ctx: ClipContext, xz: np.ndarray | None = None) -> Trajectory:
    tf = ctx.t_fine
    return Trajectory(tf, np.zeros((len(tf), 2)) if xz is None else xz, np.zeros(len(tf)))


def _toe_fwd(ctx: ClipContext) -> float:
    return float(FOOT.mean() * np.cos(ctx.style.alpha0) - 0.03)


def _stand(ctx: ClipContext, width: float | None = None, stagger: float = 0.0) -> tuple[FootPlan, FootPlan]:
    """Both feet planted for the whole clip; ``stagger`` moves the left foot forward, the right back."""
    s = ctx.style
    w = s.width if width is None else width
    z = _toe_fwd(ctx)
    return (standing_plan(0.5 * w, z + stagger, s.toe_out), standing_plan(-0.5 * w, z - stagger, -s.toe_out))


def _motion(ctx: ClipContext, feet=None, traj=None, **kw) -> Motion:
    left, right = feet if feet is not None else _stand(ctx)
    return Motion(left, right, traj if traj is not None else _still(ctx), ctx.n_frames, **kw)


def _repeat(ctx: ClipContext, period: float, lead: float, duration: float | None = None) -> np.ndarray:
    """Start times (from the clip start) of the action's repetitions; the count that fits is written back
    to ``ctx.params`` so the captions say how many there are."""
    span = ctx.duration if duration is None else duration
    starts, _ = repeats(span, period, lead, ctx.rng, int(ctx.params.get("count", 1)))
    ctx.params["count"] = len(starts)
    return starts


def _sides(choice: str) -> tuple[int, ...]:
    return {"left": (0,), "right": (1,), "both": (0, 1)}[choice]


def _pick_side(rng, p_right: float = 0.6, p_both: float = 0.0) -> str:
    u = rng.random()
    return "both" if u < p_both else "right" if u < p_both + p_right else "left"


# --- standing idle ---------------------------------------------------------------------------------

def _sample_idle(rng):
    return {"shift": float(rng.uniform(0.02, 0.06)), "shift_hz": float(rng.uniform(0.15, 0.35)),
            "look": float(rng.uniform(0.0, 0.6))}


def _build_idle(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx)
    m.root_off[:, 1] = p["shift"] * np.sin(2 * np.pi * p["shift_hz"] * tau + ctx.rng.uniform(0, 2 * np.pi))
    m.spine_pitch += 0.02 * np.sin(2 * np.pi * 0.25 * tau)
    m.neck_twist += p["look"] * ctx.noise(tau, 0.15)
    m.neck_pitch += 0.1 * ctx.noise(tau, 0.1)
    return m


# --- arm gestures ----------------------------------------------------------------------------------

def _sample_wave(rng):
    return {"side": _pick_side(rng, 0.6, 0.15), "hz": float(rng.uniform(1.5, 2.6)),
            "amp": float(rng.uniform(0.06, 0.12))}


def _build_wave(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx)
    start = tau[0] + ctx.rng.uniform(0.2, 0.8)
    hold = max(ctx.duration - (start - tau[0]) - 0.9 - ctx.rng.uniform(0.0, 0.6), 0.5)
    w = window(tau, start, 0.45, hold, 0.45)
    osc = p["amp"] * np.sin(2 * np.pi * p["hz"] * (tau - start))
    for side in _sides(p["side"]):
        t, pole = explicit(side, (0.2, 0.30, 0.12), (1.0, -0.7, -0.2), ctx.n_frames)
        t[:, 0] += SIDE_SIGN[side] * osc * w
        m.gesture[:, side], m.gesture_pole[:, side], m.gesture_w[:, side] = t, pole, w
    m.neck_roll += 0.05 * w * (1 if p["side"] == "left" else -1 if p["side"] == "right" else 0)
    return m


def _sample_clap(rng):
    return {"hz": float(rng.uniform(1.8, 3.0)), "height": float(rng.uniform(-0.18, 0.05))}


def _build_clap(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx)
    start = tau[0] + ctx.rng.uniform(0.2, 0.7)
    hold = max(ctx.duration - (start - tau[0]) - 0.8 - ctx.rng.uniform(0.0, 0.5), 0.5)
    w = window(tau, start, 0.35, hold, 0.4)
    closed = 0.5 * (1 - np.cos(2 * np.pi * p["hz"] * (tau - start)))
    for side in (0, 1):
        t, pole = explicit(side, (-0.07, p["height"], 0.33), (1.0, -1.0, 0.0), ctx.n_frames)
        t[:, 0] -= SIDE_SIGN[side] * 0.115 * closed
        m.gesture[:, side], m.gesture_pole[:, side], m.gesture_w[:, side] = t, pole, w
    return m


def _sample_raise(rng):
    return {"count": int(rng.integers(1, 3)), "side": _pick_side(rng, 0.15, 0.7)}


def _build_raise(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx)
    starts = _repeat(ctx, 2.2, 0.3)
    w = sum(window(tau, tau[0] + s0, 0.7, 0.6, 0.7) for s0 in starts)
    for side in _sides(p["side"]):
        t, pole = from_angles(side, 2.9 * np.ones(ctx.n_frames), 0.3, 0.1)
        m.gesture[:, side], m.gesture_pole[:, side], m.gesture_w[:, side] = t, pole, w
    m.spine_pitch -= 0.1 * w
    m.neck_pitch -= 0.2 * w
    return m


def _sample_punch(rng):
    return {"count": int(rng.integers(2, 7)), "side": _pick_side(rng, 0.3, 0.5)}


def _build_punch(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx, feet=_stand(ctx, width=ctx.style.width + 0.1, stagger=0.12))
    guard = window(tau, tau[0] + 0.1, 0.35, max(ctx.duration - 0.9, 0.3), 0.4)
    starts = _repeat(ctx, 0.55, 0.5, ctx.duration - 0.5)
    punch = np.zeros((ctx.n_frames, 2))
    for k, s0 in enumerate(starts):
        side = (k % 2) if p["side"] == "both" else _sides(p["side"])[0]
        punch[:, side] += window(tau, tau[0] + s0, 0.14, 0.06, 0.25)
    for side in (0, 1):
        g, gp = explicit(side, (-0.12, 0.02, 0.22), (0.5, -1.0, -0.3), ctx.n_frames)
        h, hp = explicit(side, (-0.14, 0.06, 0.55), (0.3, -1.0, -0.6), ctx.n_frames)
        e = punch[:, side, None]
        m.gesture[:, side] = g + (h - g) * e
        m.gesture_pole[:, side] = gp + (hp - gp) * e
        m.gesture_w[:, side] = guard
    m.spine_twist += 0.35 * (punch[:, 1] - punch[:, 0])
    m.spine_pitch += 0.1 * guard
    return m


# --- whole-body moves ------------------------------------------------------------------------------

def _sample_kick(rng):
    return {"side": _pick_side(rng, 0.6), "count": int(rng.integers(1, 4)),
            "height": float(rng.uniform(0.35, 0.6)), "reach": float(rng.uniform(0.55, 0.75))}


def _build_kick(ctx):
    p, tau, s = ctx.params, ctx.tau, ctx.style
    kick = _sides(p["side"])[0]
    feet = list(_stand(ctx))
    starts = _repeat(ctx, 1.3, 0.4)
    z = _toe_fwd(ctx)
    spot = (SIDE_SIGN[kick] * 0.5 * s.width, z, SIDE_SIGN[kick] * s.toe_out)
    t0 = tau[0] + starts + 0.35  # the weight shift comes first
    times = [(-FAR, t0[0])] + [(a + 0.55, b) for a, b in zip(t0[:-1], t0[1:])] + [(t0[-1] + 0.55, FAR)]
    swings = [{"lift": p["height"], "fwd": p["reach"], "pitch": -0.5} for _ in t0]
    feet[kick] = plan_from_events([spot] * (len(t0) + 1), times, swings)
    m = _motion(ctx, feet=tuple(feet))
    shift = sum(window(tau, a - 0.35, 0.3, 0.6, 0.35) for a in t0)
    up = sum(window(tau, a, 0.25, 0.05, 0.25) for a in t0)
    m.root_off[:, 1] = -SIDE_SIGN[kick] * 0.07 * shift
    m.spine_pitch -= 0.25 * up
    m.spine_roll += SIDE_SIGN[kick] * 0.08 * shift
    return m


def _sample_squat(rng):
    return {"count": int(rng.integers(1, 4)), "depth": float(rng.uniform(0.25, 0.45)),
            "arms": bool(rng.random() < 0.5)}


def _build_squat(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx, feet=_stand(ctx, width=ctx.style.width + 0.12))
    starts = _repeat(ctx, 2.0, 0.3)
    w = sum(window(tau, tau[0] + s0, 0.7, 0.25, 0.7) for s0 in starts)
    m.height -= p["depth"] * w
    m.root_off[:, 0] -= 0.45 * p["depth"] * w
    m.spine_pitch += 0.8 * w
    m.neck_pitch -= 0.5 * w
    m.heel = 0.0
    if p["arms"]:
        for side in (0, 1):
            t, pole = from_angles(side, 1.45 * np.ones(ctx.n_frames), 0.1, 0.1)
            m.gesture[:, side], m.gesture_pole[:, side], m.gesture_w[:, side] = t, pole, 0.9 * w
    return m


def _sample_bow(rng):
    return {"count": int(rng.integers(1, 3)), "depth": float(rng.uniform(0.5, 1.1))}


def _build_bow(ctx):
    p, tau = ctx.params, ctx.tau
    m = _motion(ctx)
    starts = _repeat(ctx, 2.4, 0.3)
    w = sum(window(tau, tau[0] + s0, 0.8, ctx.rng.uniform(0.3, 0.8), 0.8) for s0 in starts)
    m.spine_pitch += p["depth"] * w
    m.neck_pitch += 0.25 * w
    m.root_off[:, 0] -= 0.12 * p["depth"] * w
    m.posture = 1.0 - 0.5 * w
    return m


def _hop_plans(ctx, takeoff, landing, spots_l, spots_r, lift) -> tuple[FootPlan, FootPlan]:
    times = [(-FAR, takeoff[0])] + [(a, b) for a, b in zip(landing[:-1], takeoff[1:])] + [(landing[-1], FAR)]
    swings = [{"lift": lift, "pitch": 0.2}] * len(takeoff)
    return plan_from_events(spots_l, times, swings), plan_from_events(spots_r, times, swings)


def _sample_jump(rng):
    forward = rng.random() < 0.5
    return {"count": int(rng.integers(1, 4)), "height": float(rng.uniform(0.12, 0.3)),
            "distance": float(rng.uniform(0.3, 0.8)) if forward else 0.0}


def _build_jump(ctx):
    p, tau, s, tf = ctx.params, ctx.tau, ctx.style, ctx.t_fine
    h, d = p["height"], p["distance"]
    flight = 2.0 * np.sqrt(2.0 * h / G)
    starts = _repeat(ctx, 0.9 + flight + 0.4, 0.2)
    takeoff = tau[0] + starts + 0.45
    landing = takeoff + flight
    z, w = _toe_fwd(ctx), s.width
    spots_l = [(0.5 * w, z + d * j, s.toe_out) for j in range(len(takeoff) + 1)]
    spots_r = [(-0.5 * w, z + d * j, -s.toe_out) for j in range(len(takeoff) + 1)]
    feet = _hop_plans(ctx, takeoff, landing, spots_l, spots_r, h + 0.1)
    travel = sum(smootherstep((tf - a) / flight) for a in takeoff) * d
    xz = np.stack([np.zeros_like(tf), travel], -1)
    m = _motion(ctx, feet=feet, traj=_still(ctx, xz))
    crouch = sum(window(tau, a - 0.45, 0.3, 0.05, 0.1) + window(tau, b - 0.05, 0.1, 0.05, 0.35)
                 for a, b in zip(takeoff, landing))
    air = sum(np.clip((tau - a) / flight, 0, 1) * (1 - np.clip((tau - a) / flight, 0, 1)) * 4.0 for a in takeoff)
    m.height += h * air - 0.16 * crouch
    m.spine_pitch += 0.35 * crouch
    flex = -0.6 * crouch + 2.2 * air
    for side in (0, 1):
        t, pole = from_angles(side, flex, 0.15, 0.3)
        m.gesture[:, side], m.gesture_pole[:, side], m.gesture_w[:, side] = t, pole, np.clip(crouch + air, 0, 0.85)
    return m


def _sample_jacks(rng):
    return {"hop": float(rng.uniform(0.6, 0.75)), "wide": float(rng.uniform(0.5, 0.7))}


def _build_jacks(ctx):
    p, tau, s = ctx.params, ctx.tau, ctx.style
    flight = 0.24
    starts, _ = repeats(ctx.duration, p["hop"], 0.3, ctx.rng, 16)
    takeoff = tau[0] + starts + p["hop"] - flight
    landing = takeoff + flight
    z = _toe_fwd(ctx)
    widths = [s.width if j % 2 == 0 else p["wide"] for j in range(len(takeoff) + 1)]
    spots_l = [(0.5 * w, z, s.toe_out + 0.3 * (w > s.width)) for w in widths]
    spots_r = [(-0.5 * w, z, -s.toe_out - 0.3 * (w > s.width)) for w in widths]
    feet = _hop_plans(ctx, takeoff, landing, spots_l, spots_r, 0.09)
    m = _motion(ctx, feet=feet)
    # Arms follow the legs: up while the feet are apart, down while together.
    open_ = np.zeros(ctx.n_frames)
    for j, a in enumerate(takeoff):
        step = smootherstep((tau - a + 0.15) / (flight + 0.3))
        open_ += step if j % 2 == 0 else -step
    air = sum(np.sin(np.pi * np.clip((tau - a) / flight, 0, 1)) for a in takeoff)
    m.height += 0.06 * air - 0.05 * (1 - air)
    env = window(tau, tau[0], 0.2, ctx.duration, 0.2)
    for side in (0, 1):
        t, pole = from_angles(side, 0.0 * open_, 0.2 + 2.6 * open_, 0.15)
        m.gesture[:, side], m.gesture_pole[:, side], m.gesture_w[:, side] = t, pole, env
    return m


SPECS = (
    ActionSpec("stand_idle", _sample_idle, _build_idle, (41, 196), "ID"),
    ActionSpec("wave", _sample_wave, _build_wave, (50, 160)),
    ActionSpec("clap", _sample_clap, _build_clap, (41, 140)),
    ActionSpec("raise_arms", _sample_raise, _build_raise, (50, 140)),
    ActionSpec("punch", _sample_punch, _build_punch, (50, 160)),
    ActionSpec("kick", _sample_kick, _build_kick, (41, 140)),
    ActionSpec("squat", _sample_squat, _build_squat, (50, 160)),
    ActionSpec("bow", _sample_bow, _build_bow, (56, 150)),
    ActionSpec("jump", _sample_jump, _build_jump, (41, 140)),
    ActionSpec("jumping_jacks", _sample_jacks, _build_jacks, (50, 160)),
)
