"""Motion samples (gss.motions) turned into the controllers' task targets, for a whole episode.

The reference motions give Euler-angle poses and their time derivatives in the platform frame;
the task model works with rotation matrices and angular velocities, the swing foot relative to
the torso in single stance and the second sole relative to the first in double stance. The
conversion is done once, vectorised over every tick, so a controller tick only indexes arrays.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gss.control.adjustments import Target
from gss.control.task_model import TaskState
from gss.motions import STANCE, ReferenceMotion, make_motion
from robot_io.frames import (
    cross3,
    euler321_matrix,
    euler_rates_to_angular_acceleration,
    euler_rates_to_angular_velocity,
)

LEGS = ("L", "R")
# Stance configurations as one number per tick (recorded, and keys of the learned mappings: B
# differs with the constraint): reference leg first.
STANCES: tuple[tuple[str, ...], ...] = (("L", "R"), ("R", "L"), ("L",), ("R",))


def stance_code(stance: tuple[str, ...]) -> int:
    """0: double on L, 1: double on R, 2: single L, 3: single R."""
    try:
        return STANCES.index(tuple(stance))
    except ValueError:
        raise ValueError(f"unknown stance {stance!r}") from None


def _twist(pose: np.ndarray, vel: np.ndarray, acc: np.ndarray):
    """(linear, angular) velocity and acceleration (N,6) from Euler poses and their derivatives."""
    ang, dang, ddang = pose[:, 3:], vel[:, 3:], acc[:, 3:]
    v = np.concatenate([vel[:, :3], euler_rates_to_angular_velocity(ang, dang)], axis=1)
    a = np.concatenate([acc[:, :3], euler_rates_to_angular_acceleration(ang, dang, ddang)], axis=1)
    return v, a


class MotionTargets:
    """Targets of every tick of a reference motion (held at the last one past its end)."""

    def __init__(self, motion: ReferenceMotion) -> None:
        self.motion = motion
        arr = motion.arrays
        self.n = len(arr.phase)
        self.phase = arr.phase.astype(int)
        self.ref = np.where(arr.reference == 0, "L", "R")
        self.torso_rot = euler321_matrix(arr.torso_pose[:, 3:])
        self.torso_pos = arr.torso_pose[:, :3]
        self.torso_vel, self.torso_acc = _twist(arr.torso_pose, arr.torso_vel, arr.torso_acc)
        self.sole_pos = {leg: arr.sole_pose[leg][:, :3] for leg in LEGS}
        self.sole_rot = {leg: euler321_matrix(arr.sole_pose[leg][:, 3:]) for leg in LEGS}
        self.sole_twist = {
            leg: _twist(arr.sole_pose[leg], arr.sole_vel[leg], arr.sole_acc[leg]) for leg in LEGS
        }
        self.foot_pos = arr.foot_pose[:, :3]
        self.foot_rot = euler321_matrix(arr.foot_pose[:, 3:])
        self.foot_vel, self.foot_acc = _twist(arr.foot_pose, arr.foot_vel, arr.foot_acc)
        self.joints = arr.joints
        self.com, self.com_vel, self.com_acc = arr.com, arr.com_vel, arr.com_acc
        self.zmp = arr.zmp[:, :2]
        self.double = np.array([len(STANCE[int(p)]) == 2 for p in self.phase])
        # per tick: the first tick of the contact phase it lies in (how long a stance has lasted)
        change = np.r_[True, self.phase[1:] != self.phase[:-1]]
        self.phase_start = np.maximum.accumulate(np.where(change, np.arange(self.n), 0))
        self.next_double = self._next_double()
        self.touchdown_in = self._touchdown_in(arr.dt)
        self.footprint_centre = self._footprint_centre()
        self.ang, self.ang_rate = self._reference_momentum(arr)

    def _next_double(self) -> np.ndarray:
        """Per tick: the first double-support tick at or after it; -1 where none follows."""
        nxt = np.flatnonzero(self.double)
        if not len(nxt):
            return np.full(self.n, -1)
        j = np.searchsorted(nxt, np.arange(self.n))
        return np.where(j < len(nxt), nxt[np.minimum(j, len(nxt) - 1)], -1)

    def _touchdown_in(self, dt: float) -> np.ndarray:
        """Per tick: seconds left before the next touchdown; 0 in double support, inf for a foot
        that is never put down again (the foot families' landing guard is measured by it)."""
        ticks = np.arange(self.n)
        left = np.where(self.next_double >= 0, (self.next_double - ticks) * dt, np.inf)
        return np.where(self.double, 0.0, left)

    def _footprint_centre(self) -> np.ndarray:
        """Per tick: the midpoint of the feet where they stand or will next stand on the
        platform (the sole positions at the next double-support tick, z = 0 on the platform);
        NaN where no double support follows (a foot that is never put down again)."""
        out = np.full((self.n, 3), np.nan)
        ok = self.next_double >= 0
        at = self.next_double[ok]
        out[ok] = 0.5 * (self.sole_pos["L"][at] + self.sole_pos["R"][at])
        out[ok, 2] = 0.0
        return out

    def _reference_momentum(self, arr) -> tuple[np.ndarray, np.ndarray]:
        """The motion's centroidal angular momentum per tick (zero for a motion at rest)."""
        moving = np.abs(arr.joint_vel).max(axis=1) > 1e-9
        ang = np.zeros((self.n, 3))
        if moving.any():
            import pinocchio as pin

            from gss.control.task_model import PlatformKinematics, TaskModel
            from robot_io.kinematics import RobotKinematics

            model = TaskModel(RobotKinematics.default())
            rest = PlatformKinematics.at_rest(model.g)
            for k in np.flatnonzero(moving):
                t = self.target(int(k), momentum=False)
                st = model.update(
                    arr.joints[k],
                    arr.joint_vel[k],
                    t.stance,
                    pin.SE3(t.ref_sole_rot, t.ref_sole_pos),
                    rest,
                )
                ang[k] = st.ang_momentum
        return ang, np.gradient(ang, arr.dt, axis=0)

    def target(self, tick: int, momentum: bool = True, landed: int | None = None) -> Target:
        """The target of motion tick `tick`. `landed`: the swing foot has touched down ahead of
        the plan, whose touchdown is at that tick: double support on its landing pose, while the
        rest of the sample (the CoM, θ^d) keeps the plan's clock (gss.control.gating)."""
        k = min(max(tick, 0), self.n - 1)
        ref = str(self.ref[k])
        other = "R" if ref == "L" else "L"
        legs = STANCE[int(self.phase[k])]
        double = len(legs) == 2 or landed is not None
        sole = None
        stance = (ref, other) if double else legs
        ref_leg = stance[0]
        ref_pos, ref_rot = self.sole_pos[ref_leg][k], self.sole_rot[ref_leg][k]
        if double:
            j = k if landed is None else min(max(landed, 0), self.n - 1)
            oth_pos, oth_rot = self.sole_pos[other][j], self.sole_rot[other][j]
            swing_pos = ref_rot.T @ (oth_pos - ref_pos)
            swing_rot = ref_rot.T @ oth_rot
            swing_vel = swing_acc = np.zeros(6)  # both soles rest on the platform
            centre = 0.5 * (ref_pos + oth_pos)
        else:
            swing_pos, swing_rot = self.foot_pos[k], self.foot_rot[k]
            swing_vel, swing_acc = self.foot_vel[k], self.foot_acc[k]
            centre = ref_pos
            vel, acc = self.sole_twist[other]
            sole = (self.sole_pos[other][k], self.sole_rot[other][k], vel[k], acc[k])
        footprint = self.footprint_centre[k]
        return Target(
            stance=stance,
            ref_sole_pos=ref_pos,
            ref_sole_rot=ref_rot,
            torso_pos=self.torso_pos[k],
            torso_rot=self.torso_rot[k],
            torso_vel=self.torso_vel[k],
            torso_acc=self.torso_acc[k],
            swing_pos=swing_pos,
            swing_rot=swing_rot,
            swing_vel=swing_vel,
            swing_acc=swing_acc,
            support_centre=centre,
            theta=self.joints[k],
            com_ref=self.com[k],
            com_vel_ref=self.com_vel[k],
            com_acc_ref=self.com_acc[k],
            zmp_ref=self.zmp[k],
            ang_momentum_ref=self.ang[k] if momentum else np.zeros(3),
            ang_momentum_rate_ref=self.ang_rate[k] if momentum else np.zeros(3),
            touchdown_in=float(self.touchdown_in[k]),
            swing_sole=sole,
            footprint_centre=None if np.isnan(footprint[0]) else footprint,
        )


def motion_targets(
    name: str, rng: np.random.Generator | None = None, duration: float = 20.0
) -> MotionTargets:
    """Targets of the motion called `name` ("double", "single", "stepping")."""
    return MotionTargets(make_motion(name, rng or np.random.default_rng(0), duration))


PLACEMENTS = ("plan", "torso", "foot")


def anchored_swing(
    target: Target, state: TaskState, torso_acc: np.ndarray, along: str = "plan"
) -> Target:
    """The swing-foot target relative to the robot's torso as it is, not as planned.

    The plan gives the swing sole relative to its own torso; a balance controller moves the
    torso away from the plan (it leans upright on a tilted platform, shifts the CoM), and a foot
    held relative to that torso lands tilted and displaced on the platform, or meets a platform
    that tilts up under it. Here the sole's planned pose in the platform frame is expressed
    relative to the torso's current pose and twist (`state`, platform frame), with the exact
    relative rates; `torso_acc` (6,) is the torso's expected acceleration.

    `along` says where along the platform the sole is placed; its height above the platform
    and its attitude are always the plan's:
    - "plan": where the plan puts it;
    - "torso": carried with the torso as the plan carries it from its own torso. For selections
      that do not hold the body's position on the platform (TE: forces and moments only): their
      body drifts, feet put down where planned fall behind it step after step, and feet carried
      with it keep the gait consistent (measured: docs/motions.md);
    - "foot": where the swing foot is. For selections that leave the foot's x and y to a balance
      row (FC, FB move the CoM or the ZMP with the swing leg): the height row then holds the
      sole above the platform where the foot is, not where the plan would have it.
    Double support is returned unchanged.
    """
    if along not in PLACEMENTS:
        raise ValueError(f"along must be one of {', '.join(PLACEMENTS)}, got {along!r}")
    if target.swing_sole is None:
        return target
    pos_f, rot_f, twist_f, acc_f = target.swing_sole
    if along == "torso":
        pos_f, twist_f, acc_f = _carried_along(target, state, torso_acc, pos_f, twist_f, acc_f)
    elif along == "foot":
        pos_f, twist_f, acc_f = _where_the_foot_is(state, pos_f, twist_f, acc_f)
    rt = state.torso_rot.T
    w_b = rt @ state.torso_vel[3:]
    wd_b = rt @ torso_acc[3:]
    r = rt @ (pos_f - state.torso_pos)
    dv = rt @ (twist_f[:3] - state.torso_vel[:3])
    dr = dv - cross3(w_b, r)
    ddr = rt @ (acc_f[:3] - torso_acc[:3]) - cross3(w_b, dv) - cross3(wd_b, r) - cross3(w_b, dr)
    w_rel = rt @ (twist_f[3:] - state.torso_vel[3:])
    wd_rel = rt @ (acc_f[3:] - torso_acc[3:]) - cross3(w_b, w_rel)
    return dataclasses.replace(
        target,
        swing_pos=r,
        swing_rot=rt @ rot_f,
        swing_vel=np.concatenate([dr, w_rel]),
        swing_acc=np.concatenate([ddr, wd_rel]),
    )


def _torso_point(
    state: TaskState, rel_pos: np.ndarray, rel_vel: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A point given relative to the torso (torso axes, with its rate there): its arm and
    relative rate in platform axes, and its platform-frame position and velocity."""
    rot = state.torso_rot
    arm = rot @ rel_pos
    rel_v = rot @ rel_vel
    pos = state.torso_pos + arm
    vel = state.torso_vel[:3] + cross3(state.torso_vel[3:], arm) + rel_v
    return arm, rel_v, pos, vel


def _carried_along(
    target: Target,
    state: TaskState,
    torso_acc: np.ndarray,
    pos_f: np.ndarray,
    twist_f: np.ndarray,
    acc_f: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planned sole with its platform x, y (and their rates) where the plan's torso-relative
    target puts it from the torso as it is; z and the attitude stay the plan's on the platform."""
    arm, rel_v, pos, vel = _torso_point(state, target.swing_pos, target.swing_vel[:3])
    w = state.torso_vel[3:]
    acc = torso_acc[:3] + cross3(torso_acc[3:], arm) + state.torso_rot @ target.swing_acc[:3]
    acc = acc + cross3(w, cross3(w, arm)) + 2.0 * cross3(w, rel_v)
    return (
        np.r_[pos[:2], pos_f[2]],
        np.r_[vel[:2], twist_f[2:]],
        np.r_[acc[:2], acc_f[2:]],
    )


def _where_the_foot_is(
    state: TaskState, pos_f: np.ndarray, twist_f: np.ndarray, acc_f: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planned sole moved along the platform to where the swing foot is, with the foot's
    own x, y rates (their accelerations are left to the balance rows); z and the attitude stay
    the plan's on the platform."""
    _, _, pos, vel = _torso_point(state, state.swing_pos, state.swing_vel[:3])
    return (
        np.r_[pos[:2], pos_f[2]],
        np.r_[vel[:2], twist_f[2:]],
        np.r_[0.0, 0.0, acc_f[2:]],
    )
