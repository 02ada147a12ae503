"""Stepping content: walks in every direction, runs, jogging in place, turns and circles.

All of it goes through :func:`stepping`: body-frame velocities and a yaw rate on the fine grid
give the base path, the cadence (scaled by the style, with the style's irregularity) gives the
gait phase, and the phase gives footstep plans (``gait.step_plans``). A style's limp makes the gait
asymmetric: the hurt foot is planted for a shorter share of the cycle and the sound foot lands sooner.
Step length is capped (speed is lowered, not the cadence) so a planted foot is always within reach.
"""
from __future__ import annotations

import numpy as np

from .context import ActionSpec, ClipContext, Motion
from .gait import integrate_path, smoothstep, step_plans, cumulative
from .kinematics import FOOT

WALK_BETA, RUN_BETA = 0.62, 0.36


def _pace(v: float, slow: float, fast: float) -> str:
    return "slow" if v < slow else "fast" if v > fast else "normal"


def stepping(ctx: ClipContext, v_fwd, v_left, yaw_rate, steps_per_s: float, *, running: bool = False,
             max_step: float = 0.8, width_add: float = 0.0, lift: float | None = None,
             swing: float = 1.0, elbow: float = 0.0) -> Motion:
    """A stepping ``Motion``. Velocities (m/s) and yaw rate (rad/s) are scalars or arrays on ``ctx.t_fine``."""
    s, rng, tf = ctx.style, ctx.rng, ctx.t_fine
    v_fwd = np.broadcast_to(np.asarray(v_fwd, dtype=np.float64), tf.shape) * s.speed
    v_left = np.broadcast_to(np.asarray(v_left, dtype=np.float64), tf.shape) * s.speed
    cadence = steps_per_s * s.cadence
    peak = float(np.max(np.hypot(v_fwd, v_left)))
    if peak / cadence > max_step:
        v_fwd, v_left = v_fwd * (max_step * cadence / peak), v_left * (max_step * cadence / peak)
    yaw_rate = np.broadcast_to(np.asarray(yaw_rate, dtype=np.float64), tf.shape)
    if s.wobble > 0:
        yaw_rate = yaw_rate + 1.2 * s.wobble * ctx.noise(tf, 0.2)
    traj = integrate_path(tf, v_fwd, v_left, yaw_rate)

    rate = 0.5 * cadence * np.clip(1.0 + s.rate_noise * ctx.noise(tf, 0.6), 0.4, None)
    phase = rng.uniform(0.0, 1.0) + cumulative(tf, rate)
    beta = (RUN_BETA if running else WALK_BETA) + s.beta
    hurt_l, hurt_r = max(s.limp, 0.0), max(-s.limp, 0.0)
    betas = (beta - 0.12 * hurt_l + 0.08 * hurt_r, beta - 0.12 * hurt_r + 0.08 * hurt_l)
    offsets = (0.0, 0.5 - 0.1 * s.limp)
    base_lift = s.lift if lift is None else max(lift, s.lift)
    lifts = (max(0.075, base_lift * (1 - 0.35 * hurt_l)), max(0.075, base_lift * (1 - 0.35 * hurt_r)))
    toe_fwd = FOOT.mean() * np.cos(s.alpha0) - 0.03
    left, right = step_plans(traj, tf, phase, offsets=offsets, betas=betas, width=s.width + width_add,
                             toe_fwd=toe_fwd, toe_out=s.toe_out, lifts=lifts, rng=rng, jitter=s.jitter)
    return Motion(left, right, traj, ctx.n_frames, phase=np.interp(ctx.tau, tf, phase),
                  phase_mid=0.5 * betas[0], swing=swing, running=running, elbow=elbow)


def _walk_cadence(v: float) -> float:
    return 1.0 + 0.6 * abs(v)


def _ramp(ctx: ClipContext, v: float) -> np.ndarray:
    """Constant speed, or (a third of the time) speeding up from a standstill at the start."""
    tf = ctx.t_fine
    if ctx.params.get("ramp", False):
        return v * smoothstep((tf - ctx.tau[0]) / 1.2)
    return np.full_like(tf, v)


# --- walks -----------------------------------------------------------------------------------------

def _sample_walk(rng):
    v = float(rng.uniform(0.7, 1.6))
    return {"v": v, "pace": _pace(v, 0.95, 1.35), "ramp": bool(rng.random() < 0.3),
            "curve": float(rng.normal(0.0, 0.05))}


def _build_walk(ctx):
    v = ctx.params["v"]
    return stepping(ctx, _ramp(ctx, v), 0.0, ctx.params["curve"], _walk_cadence(v))


def _sample_backward(rng):
    v = float(rng.uniform(0.4, 0.95))
    return {"v": v, "pace": _pace(v, 0.55, 0.85), "curve": float(rng.normal(0.0, 0.04))}


def _build_backward(ctx):
    v = ctx.params["v"]
    return stepping(ctx, -v, 0.0, ctx.params["curve"], 1.3 + 0.6 * v, max_step=0.55)


def _sample_sidestep(rng):
    v = float(rng.uniform(0.25, 0.5))
    return {"v": v, "pace": _pace(v, 0.3, 0.45)}


def _sidestep(direction: float):
    def build(ctx):
        v = ctx.params["v"]
        cadence = 1.6 + 0.8 * v
        width_add = 0.1
        # Keep the trailing foot from crossing the leading one: lateral travel per step < 70 % width.
        cap = 0.7 * (ctx.style.width + width_add)
        return stepping(ctx, 0.0, direction * v, 0.0, cadence, max_step=cap, width_add=width_add, swing=0.3)
    return build


def _sample_circle(rng):
    v = float(rng.uniform(0.7, 1.3))
    return {"v": v, "pace": _pace(v, 0.85, 1.2), "radius": float(rng.uniform(1.0, 2.2)),
            "turn": str(rng.choice(["left", "right"]))}


def _build_circle(ctx):
    p = ctx.params
    sign = 1.0 if p["turn"] == "left" else -1.0
    return stepping(ctx, p["v"], 0.0, sign * p["v"] / p["radius"], _walk_cadence(p["v"]))


def _sample_turn(rng):
    return {"turn": str(rng.choice(["left", "right"])), "in_place": bool(rng.random() < 0.5),
            "v": float(rng.uniform(0.7, 1.2)), "turn_time": float(rng.uniform(1.2, 2.2))}


def _build_turn(ctx):
    p, tf = ctx.params, ctx.t_fine
    sign = 1.0 if p["turn"] == "left" else -1.0
    mid = ctx.tau[0] + 0.5 * ctx.duration
    d = p["turn_time"]
    bump = np.clip(1.0 - np.abs(tf - mid) / (0.5 * d), 0.0, 1.0)
    bump = smoothstep(bump)
    yaw_rate = sign * np.pi * bump / np.trapezoid(bump, tf)
    if p["in_place"]:
        return stepping(ctx, 0.0, 0.0, yaw_rate, 1.6, swing=0.3)
    # Walk, slow down into the turn, walk back the other way.
    v = p["v"] * (1.0 - 0.7 * bump)
    return stepping(ctx, v, 0.0, yaw_rate, _walk_cadence(p["v"]))


def _sample_shuffle(rng):
    v = float(rng.uniform(0.8, 1.4))
    return {"v": v, "pace": _pace(v, 0.95, 1.25), "turn": str(rng.choice(["left", "right"]))}


def _build_shuffle(ctx):
    v = ctx.params["v"] * (1.0 if ctx.params["turn"] == "left" else -1.0)
    width_add = 0.12
    cap = 0.7 * (ctx.style.width + width_add)
    return stepping(ctx, 0.0, v, 0.0, 2.6, running=True, max_step=cap, width_add=width_add, lift=0.12,
                    swing=0.4, elbow=0.8)


# --- runs ------------------------------------------------------------------------------------------

def _sample_run(rng):
    v = float(rng.uniform(2.2, 3.6))
    return {"v": v, "pace": _pace(v, 2.5, 3.2), "curve": float(rng.normal(0.0, 0.05))}


def _build_run(ctx):
    v = ctx.params["v"]
    return stepping(ctx, v, 0.0, ctx.params["curve"], 2.5 + 0.12 * v, running=True, max_step=1.3,
                    lift=0.16, swing=1.4, elbow=1.1)


def _sample_run_backward(rng):
    v = float(rng.uniform(1.2, 2.0))
    return {"v": v, "pace": _pace(v, 1.4, 1.8)}


def _build_run_backward(ctx):
    v = ctx.params["v"]
    return stepping(ctx, -v, 0.0, 0.0, 2.6, running=True, max_step=0.8, lift=0.14, swing=1.2, elbow=1.0)


def _sample_jog(rng):
    return {"cadence": float(rng.uniform(2.5, 3.0)), "pace": "normal"}


def _build_jog(ctx):
    return stepping(ctx, 0.0, 0.0, 0.0, ctx.params["cadence"], running=True, lift=0.17, swing=1.0, elbow=1.1)


SPECS = (
    ActionSpec("walk_forward", _sample_walk, _build_walk, (60, 196), "FW"),
    ActionSpec("walk_backward", _sample_backward, _build_backward, (60, 196), "BW"),
    ActionSpec("sidestep_left", _sample_sidestep, _sidestep(1.0), (50, 160), "SW"),
    ActionSpec("sidestep_right", _sample_sidestep, _sidestep(-1.0), (50, 160), "SW"),
    ActionSpec("run", _sample_run, _build_run, (41, 140), "FR"),
    ActionSpec("run_backward", _sample_run_backward, _build_run_backward, (41, 120), "BR"),
    ActionSpec("jog_in_place", _sample_jog, _build_jog, (41, 140), ""),
    ActionSpec("side_shuffle", _sample_shuffle, _build_shuffle, (41, 140), "SR"),
    ActionSpec("turn_around", _sample_turn, _build_turn, (70, 196), "TR1"),
    ActionSpec("walk_circle", _sample_circle, _build_circle, (80, 196), ""),
)
