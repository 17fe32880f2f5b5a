"""The adjustment formulas of the 35 actions (Eq. 1–7), one parameter level at a time.

Each formula gives the target value of its action: a joint or task acceleration, an inertial force
or moment, or a ZMP position. Torso and swing-foot targets are relative to the platform (they
track the motion sample); CoM, force, moment and ZMP targets are inertial (they resist what the
platform does) and are converted to the platform frame by subtracting the acceleration the
platform itself imposes (TaskState.com_acc_induced).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gss.control.actions import COM, FORCE, JOINT, MOMENT, N_ACTIONS, SWING, TORSO, ZMP
from gss.control.gains import LevelGains
from gss.control.task_model import PlatformKinematics, TaskState, rotation_error


@dataclass
class Target:
    """The motion sample at one tick, in the frames the task model uses."""

    stance: tuple[str, ...]
    ref_sole_pos: np.ndarray  # reference stance sole, platform frame
    ref_sole_rot: np.ndarray
    torso_pos: np.ndarray  # platform frame
    torso_rot: np.ndarray
    torso_vel: np.ndarray  # (6,)
    torso_acc: np.ndarray  # (6,)
    swing_pos: np.ndarray  # relative to the torso (single) or to the ref sole (double)
    swing_rot: np.ndarray
    swing_vel: np.ndarray
    swing_acc: np.ndarray
    support_centre: np.ndarray  # P_S = P_0: centre of the support zone, platform frame
    theta: np.ndarray  # θ^d (12,) for the reward


def limit_compensation(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, k: float, eps: float):
    """L(x, K, ε) of Eq. 2: push back linearly inside the ε-neighbourhood of either limit."""
    return np.where(
        x > hi - eps, -k * (x - hi + eps), np.where(x < lo + eps, k * (lo + eps - x), 0.0)
    )


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    vmax: np.ndarray
    amax: np.ndarray


def _pd(err_pos: np.ndarray, err_vel: np.ndarray, acc_ff: np.ndarray, g: LevelGains):
    return g.kp * err_pos + g.kd * err_vel + acc_ff


def adjustments(
    state: TaskState,
    target: Target,
    platform: PlatformKinematics,
    g: LevelGains,
    limits: JointLimits,
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    com_height: float,
) -> np.ndarray:
    """Target values q (35,) of every action at one parameter level."""
    q = np.zeros(N_ACTIONS)
    k1, k2, k3 = g.k_joint
    e1, e2, e3 = g.eps_joint
    # Eq. 1–2: single-joint actions, an increment on the current joint acceleration.
    q[JOINT] = (
        ddtheta
        + limit_compensation(theta, limits.lower, limits.upper, k1, e1)
        + limit_compensation(dtheta, -limits.vmax, limits.vmax, k2, e2)
        + limit_compensation(ddtheta, -limits.amax, limits.amax, k3, e3)
    )
    # Eq. 3: torso tracks the motion sample (relative to the stance foot).
    q[TORSO[:3]] = _pd(
        target.torso_pos - state.torso_pos,
        target.torso_vel[:3] - state.torso_vel[:3],
        target.torso_acc[:3],
        g,
    )
    q[TORSO[3:]] = _pd(
        rotation_error(target.torso_rot, state.torso_rot),
        target.torso_vel[3:] - state.torso_vel[3:],
        target.torso_acc[3:],
        g,
    )
    # Eq. 4: swing foot tracks the motion sample.
    q[SWING[:3]] = _pd(
        target.swing_pos - state.swing_pos,
        target.swing_vel[:3] - state.swing_vel[:3],
        target.swing_acc[:3],
        g,
    )
    q[SWING[3:]] = _pd(
        rotation_error(target.swing_rot, state.swing_rot),
        target.swing_vel[3:] - state.swing_vel[3:],
        target.swing_acc[3:],
        g,
    )
    # Eq. 5: CoM held vertically above the support centre, at height l_C, in world axes; the
    # target's (inertial) velocity is that of the support centre (DESIGN §19).
    up = -platform.gravity / np.linalg.norm(platform.gravity)
    com_target = target.support_centre + com_height * up
    v_target = platform.point_velocity(target.support_centre)
    a_com = g.kp * (com_target - state.com) + g.kd * (v_target - state.com_vel)
    q[COM] = a_com - state.com_acc_induced
    # Eq. 6: energy attenuation, F = −K51 m v_C and M = −K52 L_C (negative work on the robot).
    q[FORCE] = state.mass * (-g.k51 * state.com_vel - state.com_acc_induced)
    q[MOMENT] = -g.k52 * state.ang_momentum - state.ang_momentum_rate_induced
    # Eq. 7: ZMP to (1 + K6) P_CP − K6 P_0 with the capture point P_CP = P_C + Ṗ_C / ω. On a
    # tilted platform P_C is the CoM's projection along gravity onto the platform plane: that is
    # the point the pendulum falls about (without it TB fell sooner than the stiff robot).
    omega = np.sqrt(state.gravity_normal / max(state.com[2], 1e-3))
    capture = state.com_ground + state.com_vel[:2] / omega
    q[ZMP] = (1.0 + g.k6) * capture - g.k6 * target.support_centre[:2]
    return q
