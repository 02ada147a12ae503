"""Style x content: turn an action's ``Motion`` and the clip's style parameters into body ``Controls``.

The order matters for physical sense: feet first (from the plans), then the pelvis path with the
style's sway, the pelvis orientation, and only then the pelvis height, capped so every planted ankle
stays within reach (``gait.solve_root_height``). Torso, head and arms do not touch the floor, so the
style may bend them freely; the arms take the style's mode and swing, blended with the gestures.
"""
from __future__ import annotations

import numpy as np

from ...motion.skeleton import BONE_LENGTHS
from .arms import blend, style_arms
from .context import ClipContext, Motion
from .gait import TOE_Y, evaluate_plan, heading_axes, solve_root_height
from .kinematics import FOOT, LEG_REACH, REST_DIRS, SIDE_SIGN, Controls, body_rotation

_HIP_DROP = -0.5 * (REST_DIRS[1][1] * BONE_LENGTHS[1] + REST_DIRS[2][1] * BONE_LENGTHS[2])
IDLE_HZ = 0.45  # pace of the style's oscillations when the content does not step


def _feet(ctx: ClipContext, motion: Motion):
    """Ankle targets, foot directions, which feet the pelvis must keep within reach, and knee poles."""
    s = ctx.style
    states = [evaluate_plan(p, ctx.tau, s.alpha0, s.heel * motion.heel) for p in (motion.left, motion.right)]
    ankles = np.stack([st.ankle(side) for side, st in enumerate(states)], 1)
    dirs = np.stack([st.direction() for st in states], 1)
    # Reach is enforced for planted feet and for swinging feet still near the floor: a leg that could
    # not reach a low swing target would drag its toe along the floor.
    low = np.stack([st.toe[:, 1] < TOE_Y + 0.06 for st in states], 1)
    anchored = np.stack([st.contact for st in states], 1) | low
    poles = []
    for side, st in enumerate(states):
        fwd, left = heading_axes(st.yaw)
        v = fwd + (SIDE_SIGN[side] * s.knee_out) * left
        poles.append(np.stack([v[:, 0], np.zeros(len(v)), v[:, 1]], -1))
    return ankles, dirs, anchored, np.stack(poles, 1)


def compose(ctx: ClipContext, motion: Motion) -> Controls:
    """Body controls of one clip; :func:`kinematics.assemble` turns them into joints."""
    s, tau, n = ctx.style, ctx.tau, ctx.n_frames
    stepping = motion.phase is not None
    phase = motion.phase if stepping else IDLE_HZ * tau
    cyc = 2 * np.pi * (phase - motion.phase_mid)  # 0 at the left foot's mid-stance
    gait = 1.0 if stepping else 0.35  # oscillations tied to steps are weaker when standing

    ankles, foot_dirs, anchored, knee_poles = _feet(ctx, motion)

    # Pelvis path: base path, the action's offset, sway towards the planted foot, limp weight shift.
    base_xz, yaw = motion.traj.at(tau)
    fwd, left = heading_axes(yaw)
    lateral = gait * s.sway * np.cos(cyc) - 0.04 * s.limp * (1.0 - gait) + motion.root_off[:, 1]
    if s.wobble > 0:
        lateral = lateral + 0.15 * s.wobble * ctx.noise(tau, 0.25)
    root_xz = base_xz + fwd * motion.root_off[:, :1] + left * lateral[:, None]

    # Pelvis orientation: counter-twist against the shoulders, drop on the swing side.
    twist = s.twist_amp * np.cos(2 * np.pi * phase) * (motion.swing if stepping else 0.0)
    pelvis_yaw = yaw - 0.5 * twist
    pelvis_pitch = np.full(n, s.pelvis_pitch)
    pelvis_roll = -0.5 * gait * s.roll_amp * np.cos(cyc)
    rp = body_rotation(pelvis_yaw, pelvis_pitch, pelvis_roll)

    # Pelvis height: the style's leg extension and bob, the action's offsets, capped by reach.
    stand = TOE_Y + FOOT.mean() * np.sin(s.alpha0) + s.leg_ext * LEG_REACH.mean() + _HIP_DROP
    if stepping:
        bob = (-1.0 if motion.running else 1.0) * s.bob * np.cos(2 * cyc)
    else:
        bob = 0.5 * s.bob * np.cos(2 * np.pi * 2.0 * phase)
    desired = stand + bob + motion.height
    # Smoothing runs over frames; under a warped (robot) clock it would let the pelvis drift while frozen.
    root_y = solve_root_height(desired, root_xz, rp, ankles, anchored, radius=0 if s.tick > 0 else 3)
    root = np.stack([root_xz[:, 0], root_y, root_xz[:, 1]], -1)

    # Torso: the style's posture (scaled down where the content brings its own), waddle, banking, limp.
    post = motion.posture
    roll = post * s.spine_roll + 1.2 * gait * s.roll_amp * np.cos(cyc) + motion.spine_roll
    if s.bank_amp > 0:
        roll = roll + s.bank_amp * np.sin(np.pi * phase + 0.3 * ctx.noise(tau, 0.2))
    if s.limp != 0:
        # Lean over the sound leg while the hurt one carries weight.
        roll = roll - 0.12 * s.limp * np.clip(np.cos(cyc), 0, None) * gait
    spine_pitch = post * s.spine_pitch + motion.spine_pitch
    spine_twist = 1.5 * twist + motion.spine_twist
    neck_pitch = post * s.neck_pitch + s.head_bob * np.sin(2 * cyc) + motion.neck_pitch
    neck_roll = s.neck_roll * (1.0 + 0.5 * ctx.noise(tau, 0.2) * (s.wobble > 0)) + motion.neck_roll
    girdle = np.ones((n, 2))

    # Arms: the style's mode and swing, then the content's gestures.
    base = style_arms(s, phase, motion.swing, tau, motion.elbow)
    wrist, elbow_pole = blend(base, motion.gesture, motion.gesture_pole, motion.gesture_w)
    gravity = (1.0 - motion.gesture_w) * s.arm_gravity

    return Controls(
        root=root, yaw=pelvis_yaw, pelvis_pitch=pelvis_pitch, pelvis_roll=pelvis_roll,
        spine_pitch=spine_pitch, spine_roll=roll, spine_twist=spine_twist,
        neck_pitch=neck_pitch, neck_roll=neck_roll, neck_twist=motion.neck_twist - twist,
        shrug=s.shrug * girdle, collar_fwd=s.collar_fwd * girdle,
        ankle=ankles, foot_dir=foot_dirs, knee_pole=knee_poles,
        wrist=wrist, elbow_pole=elbow_pole, arm_gravity=gravity,
    )
