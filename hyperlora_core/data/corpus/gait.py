"""Feet and root for a synthetic body: footstep plans, swing trajectories, and the root height.

Why feet never slide: a foot is described by a plan of *plants* (toe position on the floor, yaw,
and the time interval of contact) with swings between consecutive plants. While planted the toe
target is a constant, the ankle pivots about the toe (heel lift), and the leg reaches it with exact
IK; the root height is then capped so that every planted ankle is within reach of its hip. The cap
is smoothed only from below (erode, then average within the erosion radius), so it stays a cap.

A swing lifts the toe first and moves it sideways only once it is clear of the floor (delayed,
eased horizontal progress), and lands the same way: the foot-skating metric (toe below 5 cm while
moving faster than 0.5 m/s) then sees no skating, and the motion looks like a step, not a shuffle.

Locomotion (``step_plans``) derives plants from a gait phase: foot ``j`` is planted over the phase
interval ``[k + offset_j, k + offset_j + beta_j)`` of every cycle ``k``, at the spot under its hip
at mid-stance along the body's base path. Times are seconds of *motion time* (a style may warp it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d

from .kinematics import FOOT, LEG_REACH, SIDE_SIGN, hip_positions

TOE_Y = 0.02  # toe height of a planted foot; the writer puts the floor at the lowest joint
FAR = 1.0e6  # "forever" for the first and last contact of a plan
SWING_DELAY = 0.2  # share of a swing at each end spent lifting / lowering before moving across
ROOT_REACH = 0.998  # planted legs are never straighter than this share of their length


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def smootherstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def heading_axes(yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and left unit vectors (..., 2) in the floor plane (x, z) for a heading ``yaw``."""
    s, c = np.sin(yaw), np.cos(yaw)
    return np.stack([s, c], -1), np.stack([c, -s], -1)


@dataclass
class Trajectory:
    """The body's base path: planar position (x, z) and heading on a fine time grid."""

    t: np.ndarray
    xz: np.ndarray
    yaw: np.ndarray

    def at(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xz = np.stack([np.interp(tau, self.t, self.xz[:, 0]), np.interp(tau, self.t, self.xz[:, 1])], -1)
        return xz, np.interp(tau, self.t, self.yaw)


def cumulative(t: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral of ``rate`` over the grid ``t`` (first axis), zero at t[0]."""
    dt = np.diff(t).reshape((-1,) + (1,) * (rate.ndim - 1))
    steps = 0.5 * (rate[1:] + rate[:-1]) * dt
    return np.concatenate([np.zeros_like(rate[:1]), np.cumsum(steps, axis=0)], axis=0)


def integrate_path(t: np.ndarray, v_fwd: np.ndarray, v_left: np.ndarray, yaw_rate: np.ndarray,
                   yaw0: float = 0.0) -> Trajectory:
    """Base path from body-frame velocities (m/s) and a yaw rate (rad/s); the path passes (0, 0) at t = 0."""
    yaw = yaw0 + cumulative(t, yaw_rate)
    fwd, left = heading_axes(yaw)
    vel = v_fwd[:, None] * fwd + v_left[:, None] * left
    xz = cumulative(t, vel)
    xz -= np.stack([np.interp(0.0, t, xz[:, 0]), np.interp(0.0, t, xz[:, 1])])
    yaw -= np.interp(0.0, t, yaw) - yaw0
    return Trajectory(t, xz, yaw)


@dataclass
class FootPlan:
    """Plants of one foot and the swings between them.

    Plant ``i`` holds the toe at (``x[i]``, ``z[i]``) with heading ``yaw[i]`` from ``t_on[i]`` to
    ``t_off[i]``; swing ``i`` (arrays of length K-1) goes from plant ``i`` to plant ``i + 1`` and peaks
    ``lift`` above the floor, ``fwd``/``lat`` metres off the straight line (in the foot's heading
    frame, lat > 0 to the left), with the toe pitched ``pitch`` radians further down at mid-swing.
    """

    t_on: np.ndarray
    t_off: np.ndarray
    x: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    lift: np.ndarray
    fwd: np.ndarray
    lat: np.ndarray
    pitch: np.ndarray


def standing_plan(x: float, z: float, yaw: float) -> FootPlan:
    """A foot planted at one spot for the whole clip."""
    arr = lambda v: np.array([v], dtype=np.float64)  # noqa: E731
    empty = np.zeros(0)
    return FootPlan(arr(-FAR), arr(FAR), arr(x), arr(z), arr(yaw), empty, empty, empty, empty)


def plan_from_events(spots: list[tuple[float, float, float]], times: list[tuple[float, float]],
                     swings: list[dict]) -> FootPlan:
    """A plan from explicit plants ``(x, z, yaw)``, their ``(t_on, t_off)`` and swing parameter dicts.

    The first plant starts and the last ends at +-FAR, whatever ``times`` say.
    """
    on = np.array([t[0] for t in times], dtype=np.float64)
    off = np.array([t[1] for t in times], dtype=np.float64)
    on[0], off[-1] = -FAR, FAR
    spot = np.array(spots, dtype=np.float64).reshape(-1, 3)
    get = lambda key, default: np.array([s.get(key, default) for s in swings], dtype=np.float64)  # noqa: E731
    return FootPlan(on, off, spot[:, 0], spot[:, 1], spot[:, 2],
                    get("lift", 0.1), get("fwd", 0.0), get("lat", 0.0), get("pitch", 0.0))


@dataclass
class FootState:
    """A foot over the clip: toe target (T, 3), heading (T,), toe pitch (T,), planted flag (T,)."""

    toe: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    contact: np.ndarray

    def direction(self) -> np.ndarray:
        """(T, 3) unit ankle -> toe vectors."""
        cp = np.cos(self.pitch)
        return np.stack([np.sin(self.yaw) * cp, -np.sin(self.pitch), np.cos(self.yaw) * cp], -1)

    def ankle(self, side: int) -> np.ndarray:
        return self.toe - FOOT[side] * self.direction()


def evaluate_plan(plan: FootPlan, tau: np.ndarray, alpha0: float, heel: float) -> FootState:
    """The foot at motion times ``tau``: toe target, heading, pitch and contact.

    ``alpha0`` is the planted foot's pitch (how far the toe points down from the ankle), ``heel``
    the extra pitch of the heel lift that ends a contact and starts the following swing.
    """
    k = len(plan.t_on)
    i = np.clip(np.searchsorted(plan.t_on, tau, side="right") - 1, 0, k - 1)
    nxt = np.minimum(i + 1, k - 1)
    contact = (tau < plan.t_off[i]) | (i == k - 1)
    sw = np.minimum(i, max(k - 2, 0))  # swing index (only read where not in contact)

    # Planted: the toe stays put; the heel rises over the last part of the contact.
    dur = plan.t_off[i] - plan.t_on[i]
    heel_time = np.maximum(np.minimum(0.35 * dur, 0.25), 1e-3)
    ramp = smoothstep((tau - (plan.t_off[i] - heel_time)) / heel_time)
    x, z, yaw = plan.x[i].copy(), plan.z[i].copy(), plan.yaw[i].copy()
    y = np.full_like(tau, TOE_Y)
    pitch = alpha0 + heel * ramp

    if k > 1:
        span = np.maximum(plan.t_on[nxt] - plan.t_off[i], 1e-6)
        s = np.clip((tau - plan.t_off[i]) / span, 0.0, 1.0)
        across = smoothstep((s - SWING_DELAY) / (1.0 - 2.0 * SWING_DELAY))
        up = np.sqrt(np.sin(np.pi * s))
        bump = np.sin(np.pi * s)
        sy = plan.yaw[i] + (plan.yaw[nxt] - plan.yaw[i]) * across
        fwd, left = heading_axes(sy)
        off = plan.fwd[sw][:, None] * bump[:, None] * fwd + plan.lat[sw][:, None] * bump[:, None] * left
        sx = plan.x[i] + (plan.x[nxt] - plan.x[i]) * across + off[:, 0]
        sz = plan.z[i] + (plan.z[nxt] - plan.z[i]) * across + off[:, 1]
        sp = alpha0 + heel * (1.0 - across) + plan.pitch[sw] * bump
        swing = ~contact
        x, z, yaw = np.where(swing, sx, x), np.where(swing, sz, z), np.where(swing, sy, yaw)
        y = np.where(swing, TOE_Y + plan.lift[sw] * up, y)
        pitch = np.where(swing, sp, pitch)
    return FootState(np.stack([x, y, z], -1), yaw, pitch, contact)


def step_plans(traj: Trajectory, phase_t: np.ndarray, phase: np.ndarray, *, offsets: tuple[float, float],
               betas: tuple[float, float], width: float, toe_fwd: float, toe_out: float,
               lifts: tuple[float, float], rng: np.random.Generator, jitter: float = 0.0) -> tuple[FootPlan, FootPlan]:
    """Left and right plans of a stepping gait driven by the cycle phase ``phase(phase_t)``.

    ``width`` is the distance between the planted toes across the body, ``toe_fwd`` how far ahead of
    the hip the toe is planted, ``toe_out`` how far each foot turns outwards (rad). ``jitter`` moves
    each plant by that many metres at random (irregular steps), drawn from ``rng``.
    """
    plans = []
    for side in (0, 1):
        lo = int(np.floor(phase[0] - offsets[side])) - 1
        hi = int(np.ceil(phase[-1] - offsets[side])) + 1
        cyc = np.arange(lo, hi + 1, dtype=np.float64) + offsets[side]
        t_on = np.interp(cyc, phase, phase_t)
        t_off = np.interp(cyc + betas[side], phase, phase_t)
        t_mid = np.interp(cyc + 0.5 * betas[side], phase, phase_t)
        xz, yaw = traj.at(t_mid)
        fwd, left = heading_axes(yaw)
        spot = xz + fwd * toe_fwd + left * (SIDE_SIGN[side] * 0.5 * width)
        if jitter > 0:
            spot = spot + rng.normal(0.0, jitter, spot.shape)
        n = len(cyc)
        lift = np.full(n - 1, lifts[side])
        zeros = np.zeros(n - 1)
        t_on[0], t_off[-1] = -FAR, FAR
        plans.append(FootPlan(t_on, t_off, spot[:, 0], spot[:, 1], yaw + SIDE_SIGN[side] * toe_out,
                              lift, zeros, zeros.copy(), zeros.copy()))
    return plans[0], plans[1]


def smooth_below(y: np.ndarray, radius: int) -> np.ndarray:
    """A smooth curve that never exceeds ``y``: erosion by ``radius`` frames, then a Hann average of that width."""
    if radius < 1:
        return y.copy()
    eroded = minimum_filter1d(y, size=2 * radius + 1, mode="nearest")
    w = np.hanning(2 * radius + 3)[1:-1]
    w /= w.sum()
    padded = np.pad(eroded, radius, mode="edge")
    return np.convolve(padded, w, mode="valid")


def solve_root_height(desired: np.ndarray, root_xz: np.ndarray, pelvis_rot: np.ndarray, ankles: np.ndarray,
                      contact: np.ndarray, radius: int = 3) -> np.ndarray:
    """Root heights as close to ``desired`` as possible with every planted ankle within reach.

    ``ankles`` (T, 2, 3) and ``contact`` (T, 2) are the ankle targets and planted flags of both feet.
    """
    root0 = np.stack([root_xz[:, 0], np.zeros(len(root_xz)), root_xz[:, 1]], -1)
    hips = hip_positions(root0, pelvis_rot)  # hips of a pelvis at height 0
    dh2 = ((hips[..., [0, 2]] - ankles[..., [0, 2]]) ** 2).sum(-1)
    reach = ROOT_REACH * LEG_REACH[None, :]
    cap = ankles[..., 1] - hips[..., 1] + np.sqrt(np.maximum(reach**2 - dh2, 0.0))
    cap = np.where(contact, cap, np.inf).min(axis=1)
    y = np.minimum(desired, cap)
    return smooth_below(y, radius)
