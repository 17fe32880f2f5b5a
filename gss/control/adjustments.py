"""The adjustment formulas of the 35 actions (Eq. 1–7), one parameter level at a time.

Each formula gives the target value of its action: a joint or task acceleration, an inertial force
or moment, or a ZMP position. Torso and swing-foot targets are relative to the platform (they
track the motion sample); CoM, force, moment and ZMP targets are inertial (they resist what the
platform does) and are converted to the platform frame by subtracting the acceleration the
platform itself imposes (TaskState.com_acc_induced).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gss.control.actions import COM, FORCE, JOINT, MOMENT, N_ACTIONS, SWING, TORSO, ZMP
from gss.control.gains import LevelGains
from gss.control.task_model import PlatformKinematics, TaskState, rotation_error
from robot_io.frames import cross3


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
    support_centre: np.ndarray  # P_S: centre of the support zone, platform frame
    theta: np.ndarray  # θ^d (12,) for the reward
    com_ref: np.ndarray  # the motion's CoM (platform frame) with its rate and acceleration
    com_vel_ref: np.ndarray
    com_acc_ref: np.ndarray
    zmp_ref: np.ndarray  # (2,) the motion's ZMP: P_0 of Eq. 7
    ang_momentum_ref: np.ndarray  # the motion's own angular momentum about its CoM and its rate
    ang_momentum_rate_ref: np.ndarray
    # Seconds to the next planned touchdown (0 in double support, inf if none is planned): the
    # foot families balance with the swing foot only while enough is left (controllers.py).
    touchdown_in: float = 0.0
    # Single support: the swing sole's planned pose (position, rotation) and twist and its rate
    # ((6,) linear, angular) in the platform frame; None in double support.
    swing_sole: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    # The midpoint of the two feet's footprints on the platform (a swing foot's is its landing
    # point), platform frame; None where no foot is to be put down again (single-leg stance).
    footprint_centre: np.ndarray | None = None


def com_support_target(
    ground: np.ndarray,
    ground_rate: np.ndarray,
    up: np.ndarray,
    com_height: float,
    platform: PlatformKinematics,
    footprint_centre: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5's CoM target (platform frame) and its inertial velocity: above the support point
    `ground` along `up`, at `com_height` counted from the feet's footprint centre where one is
    given, from `ground` itself otherwise.

    Counted from the footprint centre, a weight shift moves the CoM sideways in the world but
    not up: on a tilted platform the CoM over the uphill sole would otherwise rise by half the
    feet's spacing × sin(tilt), and the downhill leg could not reach the platform to put its
    foot down (out of reach within 25° of tilt: gss.motions.reachability, "touchdown").
    On a level platform, and wherever the support point is the footprint centre, both agree.
    """
    com_target = ground + com_height * up
    v_target = platform.point_velocity(ground) + ground_rate
    if footprint_centre is None:
        return com_target, v_target
    rise = float(up @ (footprint_centre - ground))
    if abs(rise) < 1e-9:  # numerically the same point: a standing motion's arithmetic untouched
        return com_target, v_target
    return com_target + rise * up, v_target - float(up @ ground_rate) * up


def limit_compensation(
    x: np.ndarray, lo: np.ndarray, hi: np.ndarray, k: float, eps: float
) -> np.ndarray:
    """L(x, K, ε) of Eq. 2: push back linearly inside the ε-neighbourhood of either limit."""
    return _compensation(x, hi - eps, lo + eps, hi, eps, -k, k)


def _compensation(x, hi_in, lo_in, hi, eps, neg_k, k) -> np.ndarray:
    """`limit_compensation` with its constant terms given (hi − ε, lo + ε, −K made once)."""
    return np.where(x > hi_in, neg_k * (x - hi + eps), np.where(x < lo_in, k * (lo_in - x), 0.0))


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    vmax: np.ndarray
    amax: np.ndarray

    @cached_property
    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (36,) of position, velocity and acceleration, end to end:
        Eq. 2's three compensations as one vectorised call."""
        return (
            np.concatenate([self.lower, -self.vmax, -self.amax]),
            np.concatenate([self.upper, self.vmax, self.amax]),
        )

    @cached_property
    def _made(self) -> dict:  # the per-level constants below, made once (key: gains or ε)
        return {}

    def compensation_rows(self, g: LevelGains) -> tuple[np.ndarray, ...]:
        """`limit_compensation`'s constant terms for one level's gains, made once:
        (hi − ε, lo + ε, hi, ε, −K, K) of the stacked bounds (36,)."""
        held = self._made.get(g)
        if held is None:
            lo, hi = self.stacked
            k, eps = g.joint_rows
            held = self._made[g] = (hi - eps, lo + eps, hi, eps, -k, k)
        return held

    def near_thresholds(self, eps: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
        """`joints_near_limits`' bounds for one ε triple, made once:
        (upper − ε1, lower + ε1, vmax − ε2, amax − ε3)."""
        key = tuple(eps)
        held = self._made.get(key)
        if held is None:
            e1, e2, e3 = key
            held = self._made[key] = (
                self.upper - e1,
                self.lower + e1,
                self.vmax - e2,
                self.amax - e3,
            )
        return held

    @cached_property
    def negated(self) -> tuple[np.ndarray, np.ndarray]:
        """(−vmax, −amax): the lower velocity and acceleration bounds of the integration."""
        return -self.vmax, -self.amax


def _pose_pd(pos_d, rot_d, vel_d, acc_d, pos, rot, vel, g: LevelGains) -> np.ndarray:
    """PD on a pose (Eq. 3–4): position error, rotation-vector error, twist error, feed-forward."""
    err = np.concatenate([pos_d - pos, rotation_error(rot_d, rot)])
    return g.kp * err + g.kd * (vel_d - vel) + acc_d


def _upright_about(
    r: np.ndarray, v: np.ndarray, a: np.ndarray, platform: PlatformKinematics
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A planned offset r (with its rates v, a) read in world axes and expressed in the platform
    frame: Rᵀr, with the exact rates the platform's own turning (ω, α, platform axes) adds."""
    rt = platform.rot.T
    w, al = platform.omega, platform.alpha
    pos = rt @ r
    u = rt @ v
    vel = u - cross3(w, pos)  # cross3: np.cross's arithmetic without its per-call overhead
    acc = rt @ a - 2.0 * cross3(w, u) - cross3(al, pos) + cross3(w, cross3(w, pos))
    return pos, vel, acc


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
    # Eq. 1–2: single-joint actions, an increment on the current joint acceleration; the three
    # compensations (position, velocity, acceleration) in one call, summed in that order.
    x = np.concatenate([theta, dtheta, ddtheta])
    comp = _compensation(x, *limits.compensation_rows(g))  # its constant terms once per level
    q[JOINT] = ddtheta + comp[:12] + comp[12:24] + comp[24:]
    # Eq. 3–4: torso (relative to the stance foot) and swing foot track the motion sample. The
    # sample's torso attitude is read in world axes (upright means upright in the world, as a
    # person stands on a tilted floor): relative to the platform that is R_Pᵀ R_d. Measured
    # here: keeping the torso square to the platform instead forces the legs to straighten
    # (singular AB) beyond ≈ 13° of tilt; upright, TC2 held Table 9 row 4 in 3/3 seeds, not 2/3.
    # Seen from the platform that attitude turns back against the platform's own rotation.
    # The torso's position is read the same way: the sample's offset from the support centre is
    # taken in world axes, so the whole standing posture is upright about the support centre,
    # its CoM above it along gravity (as Eq. 5 places the CoM, and as gss.motions.reachability
    # checks the joint ranges for). Read in platform axes instead, the torso height held by TB's
    # z̈_T row over-extended the downhill leg: the knee went straight at ~22° of roll (measured).
    # In a step the pivot is the feet's footprint centre, for the reason com_support_target
    # gives (the torso would rise over the uphill sole); elsewhere it is the support centre.
    pivot = target.support_centre if target.footprint_centre is None else target.footprint_centre
    torso_rot_d = platform.rot.T @ target.torso_rot
    torso_pos_d, lin_vel_d, lin_acc_d = _upright_about(
        target.torso_pos - pivot,
        target.torso_vel[:3],
        target.torso_acc[:3],
        platform,
    )
    torso_vel_d = np.concatenate([lin_vel_d, target.torso_vel[3:] - platform.omega])
    torso_acc_d = np.concatenate([lin_acc_d, target.torso_acc[3:] - platform.alpha])
    q[TORSO] = _pose_pd(
        pivot + torso_pos_d,
        torso_rot_d,
        torso_vel_d,
        torso_acc_d,
        state.torso_pos,
        state.torso_rot,
        state.torso_vel,
        g,
    )
    q[SWING] = _pose_pd(
        target.swing_pos,
        target.swing_rot,
        target.swing_vel,
        target.swing_acc,
        state.swing_pos,
        state.swing_rot,
        state.swing_vel,
        g,
    )
    # Eq. 5: CoM held vertically above the support point, at height l_C, in world axes; the
    # target's (inertial) velocity is that of the support point. The support point
    # is the motion's CoM ground point: the support centre when the motion stands still, the
    # stance sole as the motion shifts its weight (our reading for motions that move the CoM);
    # the height counts from the feet's footprint centre (com_support_target;
    # docs/design.md#adjustments).
    gravity = platform.gravity
    up = -gravity / math.sqrt(gravity.dot(gravity))  # np.linalg.norm's arithmetic
    ground = np.array([target.com_ref[0], target.com_ref[1], 0.0])
    ground_rate = np.array([target.com_vel_ref[0], target.com_vel_ref[1], 0.0])
    com_target, v_target = com_support_target(
        ground, ground_rate, up, com_height, platform, target.footprint_centre
    )
    a_com = g.kp * (com_target - state.com) + g.kd * (v_target - state.com_vel)
    q[COM] = a_com - state.com_acc_induced
    # Eq. 6: energy attenuation, F = −K51 m v_C and M = −K52 L_C (negative work on the robot).
    # v_C is inertial; the motion's own CoM rate and acceleration are let through, so that a
    # weight shift of the motion sample is not "attenuated" (zero for a standing motion).
    v_excess = state.com_vel - target.com_vel_ref
    q[FORCE] = state.mass * (target.com_acc_ref - g.k51 * v_excess - state.com_acc_induced)
    q[MOMENT] = (
        target.ang_momentum_rate_ref
        - g.k52 * (state.ang_momentum - target.ang_momentum_ref)
        - state.ang_momentum_rate_induced
    )
    # Eq. 7: ZMP to (1 + K6) P_CP − K6 P_0 with the capture point P_CP = P_C + Ṗ_C / ω. On a
    # tilted platform P_C is the CoM's projection along gravity onto the platform plane: that is
    # the point the pendulum falls about (without it TB fell sooner than the stiff robot). For a
    # motion that moves its CoM, Eq. 7 is taken about the motion's own capture point and ZMP,
    # P_ref + (1 + K6)(P_CP − P_CP,ref); for a standing motion both equal P_0 and this is Eq. 7.
    omega = np.sqrt(state.gravity_normal / max(state.com[2], 1e-3))
    capture = state.com_ground + state.com_vel[:2] / omega
    capture_ref = target.com_ref[:2] + target.com_vel_ref[:2] / omega  # relative to the platform
    q[ZMP] = target.zmp_ref + (1.0 + g.k6) * (capture - capture_ref)
    return q
