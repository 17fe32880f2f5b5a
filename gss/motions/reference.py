"""Reference motions (docs/design.md#reference-motions): double, single stance and stepping.

A motion is planned as task-space trajectories — both soles, the torso attitude and the CoM —
then turned into the whole-body reference by the exact IK of `leg_ik`: the torso position that
puts the model's CoM on its target, the joint angles θ^d, and their rates and accelerations
from the differential IK. So FK of θ^d reproduces every sampled pose, and every rate is the
exact time derivative of its pose. The whole episode is precomputed at construction; a tick is
then an array lookup.

Frames and conventions: everything is in the PLATFORM frame (x forward, y left, z up, soles on
z = 0); poses are [x, y, z, θ1, θ2, θ3] with 3-2-1 Euler angles (R = Rz Ry Rx); "rates" and
"accelerations" of a pose are the time derivatives of that 6-vector (Euler-angle rates, as the
platform's), not twists. X_F is the swing foot's sole relative to the torso (position and
attitude in torso axes); in double stance it is the non-reference foot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gss.catalog import CONTROL_DT, MOTIONS
from gss.motions.leg_ik import default_kinematics, torso_pose_for_com, whole_body_rates
from gss.motions.lipm import preview_control, preview_gains
from gss.motions.swing import DEFAULT_STEP_HEIGHT, SwingTrajectory, quintic
from gss.timeline import SINGLE_HOLD_S, SINGLE_LIFT_S, SINGLE_SHIFT_S
from robot_io.frames import (
    angular_acceleration_to_euler_accelerations,
    angular_velocity_to_euler_rates,
    euler321_from_matrix,
    euler321_matrix_scipy,
    euler_rates_to_angular_acceleration,
    euler_rates_to_angular_velocity,
)
from robot_io.kinematics import RobotKinematics, standing_posture
from robot_io.robot_model import LEGS

# Contact phase codes of the per-tick arrays and the stance legs each stands for.
DOUBLE, LEFT, RIGHT = 0, 1, 2
STANCE = {DOUBLE: ("L", "R"), LEFT: ("L",), RIGHT: ("R",)}
_LEG_CODE = {"L": 0, "R": 1}
_OTHER = {"L": "R", "R": "L"}
_SOLE_FIELDS = ("sole_pose", "sole_vel", "sole_acc")


def _relative_pose(torso: tuple, foot: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot pose relative to the torso, with its exact first and second derivatives.

    Each argument is (position, R, ṗ, ω, p̈, ω̇), world axes, (N, ...) arrays. With u = p_F − p_T
    and ω_b = Rᵀω_T: r = Rᵀu, ṙ = Rᵀu̇ − ω_b × r, r̈ = Rᵀü − ω_b × Rᵀu̇ − ω̇_b × r − ω_b × ṙ;
    the relative attitude Rᵀ R_F turns at Rᵀ(ω_F − ω_T) in torso axes.
    """
    p_t, r_t, v_t, w_t, a_t, wd_t = torso
    p_f, r_f, v_f, w_f, a_f, wd_f = foot

    def to_torso(x: np.ndarray) -> np.ndarray:
        return np.einsum("nji,nj->ni", r_t, x)

    w_b, wd_b = to_torso(w_t), to_torso(wd_t)
    r = to_torso(p_f - p_t)
    dv = to_torso(v_f - v_t)
    dr = dv - np.cross(w_b, r)
    ddr = to_torso(a_f - a_t) - np.cross(w_b, dv) - np.cross(wd_b, r) - np.cross(w_b, dr)
    w_rel = to_torso(w_f - w_t)
    wd_rel = to_torso(wd_f - wd_t) - np.cross(w_b, w_rel)
    ang = euler321_from_matrix(np.einsum("nji,njk->nik", r_t, r_f))
    rates = angular_velocity_to_euler_rates(ang, w_rel)
    accels = angular_acceleration_to_euler_accelerations(ang, rates, wd_rel)
    return (
        np.concatenate([r, ang], 1),
        np.concatenate([dr, rates], 1),
        np.concatenate([ddr, accels], 1),
    )


# ------------------------------------------------------------------------------ samples


@dataclass(frozen=True)
class MotionSample:
    """The reference at one control tick (platform frame; see the module docstring)."""

    tick: int
    time: float
    stance: tuple[str, ...]  # legs in contact: ("L", "R"), ("L",) or ("R",)
    reference_leg: str  # the stance leg the torso task is taken from
    swing_leg: str  # the foot X_F describes (the non-reference foot in double stance)
    torso_pose: np.ndarray  # X_T^d (6)
    torso_vel: np.ndarray
    torso_acc: np.ndarray
    sole_pose: dict[str, np.ndarray]  # "L", "R": (6) each
    sole_vel: dict[str, np.ndarray]
    sole_acc: dict[str, np.ndarray]
    foot_pose: np.ndarray  # X_F^d (6): swing sole relative to the torso
    foot_vel: np.ndarray
    foot_acc: np.ndarray
    com: np.ndarray  # (3)
    com_vel: np.ndarray
    com_acc: np.ndarray
    zmp: np.ndarray  # (3) the cart-table ZMP of the CoM reference, on the platform plane
    joints: np.ndarray  # θ^d (12, JOINT_NAMES order)
    joint_vel: np.ndarray
    joint_acc: np.ndarray


@dataclass(frozen=True)
class MotionArrays:
    """A whole episode's reference, one row per tick (names as in MotionSample)."""

    dt: float
    phase: np.ndarray  # (N,) DOUBLE / LEFT / RIGHT
    reference: np.ndarray  # (N,) 0 = "L", 1 = "R"
    torso_pose: np.ndarray  # (N, 6)
    torso_vel: np.ndarray
    torso_acc: np.ndarray
    sole_pose: dict[str, np.ndarray]  # (N, 6) each
    sole_vel: dict[str, np.ndarray]
    sole_acc: dict[str, np.ndarray]
    foot_pose: np.ndarray  # (N, 6)
    foot_vel: np.ndarray
    foot_acc: np.ndarray
    com: np.ndarray  # (N, 3)
    com_vel: np.ndarray
    com_acc: np.ndarray
    zmp: np.ndarray  # (N, 3)
    joints: np.ndarray  # (N, 12)
    joint_vel: np.ndarray
    joint_acc: np.ndarray

    def __len__(self) -> int:
        return len(self.phase)

    def sample(self, k: int) -> MotionSample:
        ref = LEGS[self.reference[k]]
        rows = {
            name: getattr(self, name)[k]
            for name in (
                "torso_pose torso_vel torso_acc foot_pose foot_vel foot_acc com com_vel com_acc "
                "zmp joints joint_vel joint_acc"
            ).split()
        }
        soles = {n: {s: getattr(self, n)[s][k] for s in LEGS} for n in _SOLE_FIELDS}
        return MotionSample(
            tick=k,
            time=k * self.dt,
            stance=STANCE[int(self.phase[k])],
            reference_leg=ref,
            swing_leg=_OTHER[ref],
            **soles,
            **rows,
        )


@dataclass(frozen=True)
class Footstep:
    """One planned step: `side` lifts at t_lift and lands on `landing` (6) at t_land."""

    side: str
    tick_lift: int
    tick_land: int
    t_lift: float
    t_land: float
    start: np.ndarray  # (6) sole pose at lift-off
    landing: np.ndarray  # (6) sole pose at touchdown


@dataclass
class _Plan:
    """Task-space trajectories on the tick grid: what a motion decides before the IK."""

    phase: np.ndarray
    reference: np.ndarray
    soles: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # pose, rate, accel (N, 6)
    torso_euler: tuple[np.ndarray, np.ndarray, np.ndarray]  # (N, 3) each
    com: tuple[np.ndarray, np.ndarray, np.ndarray]  # (N, 3) each


def _solve(plan: _Plan, kin: RobotKinematics, dt: float) -> MotionArrays:
    """The whole-body reference of a plan: torso from the CoM target, θ^d and all rates."""
    n = len(plan.phase)
    te, ter, tea = plan.torso_euler
    r_t = euler321_matrix_scipy(te)
    w_t = euler_rates_to_angular_velocity(te, ter)
    wd_t = euler_rates_to_angular_acceleration(te, ter, tea)
    sole = {}
    for s, (pose, rate, acc) in plan.soles.items():
        ang, dang, ddang = pose[:, 3:], rate[:, 3:], acc[:, 3:]
        w = euler_rates_to_angular_velocity(ang, dang)
        wd = euler_rates_to_angular_acceleration(ang, dang, ddang)
        sole[s] = (pose[:, :3], euler321_matrix_scipy(ang), rate[:, :3], w, acc[:, :3], wd)
    com, com_v, com_a = plan.com
    p_t, joints = torso_pose_for_com(com, r_t, sole["L"][:2], sole["R"][:2], kin=kin)
    rates = whole_body_rates(
        kin,
        p_t,
        r_t,
        joints,
        w_t,
        wd_t,
        {s: np.concatenate([sole[s][2], sole[s][3]], 1) for s in LEGS},
        {s: np.concatenate([sole[s][4], sole[s][5]], 1) for s in LEGS},
        com_v,
        com_a,
    )
    torso = (p_t, r_t, rates.torso_vel, w_t, rates.torso_acc, wd_t)
    foot = [np.empty((n, 6)) for _ in range(3)]
    for code, side in ((0, "R"), (1, "L")):  # X_F is the foot that is not the reference
        m = plan.reference == code
        if np.any(m):
            parts = _relative_pose(tuple(x[m] for x in torso), tuple(x[m] for x in sole[side]))
            for out, part in zip(foot, parts, strict=True):
                out[m] = part
    g = kin.params.gravity
    zmp = np.zeros((n, 3))
    zmp[:, :2] = com[:, :2] - com[:, 2:3] * com_a[:, :2] / (g + com_a[:, 2:3])
    return MotionArrays(
        dt=dt,
        phase=plan.phase.astype(np.int8),
        reference=plan.reference.astype(np.int8),
        torso_pose=np.concatenate([p_t, te], 1),
        torso_vel=np.concatenate([rates.torso_vel, ter], 1),
        torso_acc=np.concatenate([rates.torso_acc, tea], 1),
        sole_pose={s: plan.soles[s][0] for s in LEGS},
        sole_vel={s: plan.soles[s][1] for s in LEGS},
        sole_acc={s: plan.soles[s][2] for s in LEGS},
        foot_pose=foot[0],
        foot_vel=foot[1],
        foot_acc=foot[2],
        com=com,
        com_vel=com_v,
        com_acc=com_a,
        zmp=zmp,
        joints=joints,
        joint_vel=rates.joint_vel,
        joint_acc=rates.joint_acc,
    )


# ------------------------------------------------------------------------------ motions


@dataclass(frozen=True)
class NominalStance:
    """The nominal double stance placed on the platform: sole centres' midpoint at the origin."""

    joints: np.ndarray  # (12,)
    torso_pos: np.ndarray  # (3,)
    sole_pose: dict[str, np.ndarray]  # (6,) each, flat on z = 0
    com: np.ndarray  # (3,)


def nominal_stance(kin: RobotKinematics | None = None, knee: float | None = None) -> NominalStance:
    kin = kin or default_kinematics()
    joints = standing_posture(kin, knee)
    q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints)
    soles = kin.sole_poses(q)
    mid = 0.5 * (soles["L"].translation + soles["R"].translation)
    poses = {s: np.concatenate([soles[s].translation - mid, np.zeros(3)]) for s in LEGS}
    return NominalStance(joints, -mid, poses, kin.com(q) - mid)


def _ticks(duration: float, dt: float) -> int:
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    return round(duration / dt) + 1


def _still(pose: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.tile(pose, (n, 1)), np.zeros((n, len(pose))), np.zeros((n, len(pose)))


class ReferenceMotion:
    """A precomputed reference motion: `sample(k)` per control tick, `arrays` for all ticks.

    Ticks past the end hold the last poses at rest (every motion ends still or within a few
    µm/s of it). `footsteps` is the step plan (empty for motions without steps).
    """

    name = "motion"

    def __init__(self, arrays: MotionArrays, footsteps: tuple[Footstep, ...] = ()) -> None:
        self.arrays = arrays
        self.footsteps = footsteps

    @property
    def dt(self) -> float:
        return self.arrays.dt

    @property
    def n_ticks(self) -> int:
        return len(self.arrays)

    @property
    def duration(self) -> float:
        return (self.n_ticks - 1) * self.dt

    def __len__(self) -> int:
        return self.n_ticks

    def sample(self, k: int) -> MotionSample:
        if k < 0:
            raise IndexError(f"tick must be >= 0, got {k}")
        s = self.arrays.sample(min(int(k), self.n_ticks - 1))
        return s if k < self.n_ticks else _held(s, int(k), self.dt)

    at = sample


def _held(s: MotionSample, k: int, dt: float) -> MotionSample:
    """The last sample at a later tick: same poses, every rate and acceleration zero."""
    names = "torso_vel torso_acc foot_vel foot_acc com_vel com_acc joint_vel joint_acc".split()
    rates = {f: np.zeros_like(getattr(s, f)) for f in names}
    soles = {f: {leg: np.zeros(6) for leg in LEGS} for f in ("sole_vel", "sole_acc")}
    return replace(s, tick=k, time=k * dt, **rates, **soles)


class DoubleStance(ReferenceMotion):
    """The nominal posture held: flat feet, upright torso, CoM over the sole centres."""

    name = "double"

    def __init__(
        self,
        duration: float = 20.0,
        dt: float = CONTROL_DT,
        reference_leg: str = "L",
        knee: float | None = None,
        kin: RobotKinematics | None = None,
    ) -> None:
        kin = kin or default_kinematics()
        n = _ticks(duration, dt)
        nom = nominal_stance(kin, knee)
        plan = _Plan(
            phase=np.full(1, DOUBLE),
            reference=np.full(1, _LEG_CODE[reference_leg]),
            soles={s: _still(nom.sole_pose[s], 1) for s in LEGS},
            torso_euler=_still(np.zeros(3), 1),
            com=_still(nom.com, 1),
        )
        super().__init__(_extended(_solve(plan, kin, dt), n))  # constant: solve one tick


def _extended(a: MotionArrays, n: int) -> MotionArrays:
    """`a` continued to n ticks by repeating its last row (a motion that has come to rest)."""

    def ext(x):
        if isinstance(x, dict):
            return {k: ext(v) for k, v in x.items()}
        if not isinstance(x, np.ndarray):
            return x
        return np.concatenate([x, np.repeat(x[-1:], n - len(x), axis=0)])

    return MotionArrays(**{f: ext(getattr(a, f)) for f in a.__dataclass_fields__})


class SingleStance(ReferenceMotion):
    """Nominal double stance, CoM shifted over the `side` sole centre, then the other foot lifted.

    Timeline: `hold` s still, the CoM moves on a quintic over `shift_time` s, then the other
    foot rises `lift_height` m on a quintic over `lift_time` s and is held there, torso upright.
    """

    name = "single"

    def __init__(
        self,
        side: str = "L",
        duration: float = 20.0,
        hold: float = SINGLE_HOLD_S,
        shift_time: float = SINGLE_SHIFT_S,
        lift_time: float = SINGLE_LIFT_S,
        lift_height: float = DEFAULT_STEP_HEIGHT,
        dt: float = CONTROL_DT,
        knee: float | None = None,
        kin: RobotKinematics | None = None,
    ) -> None:
        if side not in LEGS:
            raise ValueError(f"side must be 'L' or 'R', got {side!r}")
        kin = kin or default_kinematics()
        n_total = _ticks(duration, dt)
        t_lift = hold + shift_time
        n = min(n_total, math.ceil((t_lift + lift_time) / dt) + 2)  # still after this: repeat
        t = np.arange(n) * dt
        nom = nominal_stance(kin, knee)
        other = _OTHER[side]
        # CoM: quintic from the nominal to above the stance sole centre, height unchanged.
        sig, dsig, ddsig = quintic((t - hold) / shift_time)
        delta = np.zeros(3)
        delta[:2] = nom.sole_pose[side][:2] - nom.com[:2]
        com = (
            nom.com + sig[:, None] * delta,
            dsig[:, None] * delta / shift_time,
            ddsig[:, None] * delta / shift_time**2,
        )
        lifted = nom.sole_pose[other] + np.array([0, 0, lift_height, 0, 0, 0])
        lift = SwingTrajectory(nom.sole_pose[other], lifted, t_lift, lift_time, height=0.0)
        phase = np.where(t > t_lift + 1e-9, LEFT if side == "L" else RIGHT, DOUBLE)
        plan = _Plan(
            phase=phase,
            reference=np.full(n, _LEG_CODE[side]),
            soles={side: _still(nom.sole_pose[side], n), other: lift.evaluate(t)},
            torso_euler=_still(np.zeros(3), n),
            com=com,
        )
        super().__init__(_extended(_solve(plan, kin, dt), n_total))
        self.side = side


@dataclass(frozen=True)
class SteppingConfig:
    """The stepping plan's knobs (lengths in m, times in s, angles in rad)."""

    single_support: float = 0.8
    double_support: float = 0.4
    # Before the first lift-off. At least the preview horizon (1.6 s) plus double_support, or the
    # preview controller would start the CoM with a jerk at t = 0.
    initial_stand: float = 2.0
    final_stand: float = 1.5  # after the last weight shift back to both feet
    step_length: float = 0.06  # landing x within ± this of the stance sole (platform x)
    width: tuple[float, float] = (0.12, 0.16)  # lateral distance between the sole centres
    max_yaw: float = 0.08  # landing yaw (about platform z) within ± this; 0: no turning
    step_height: float = DEFAULT_STEP_HEIGHT
    max_drift: float = 0.12  # sole x stays within ± this of the origin (steps reflect back)
    max_lateral_drift: float = 0.03  # feet midpoint y kept within about ± this
    n_steps: int | None = None  # None: as many as the duration allows


class Stepping(ReferenceMotion):
    """Stepping in place / short walks with random landing points, LIPM CoM, quintic swings.

    The plan is drawn from `rng` (same generator state, same plan). The ZMP reference sits at the
    stance sole centre in single support and moves linearly between sole centres in double
    support; ZMP preview control turns it into the CoM reference. The reference leg switches at
    each touchdown to the foot that just landed (the stance leg of the next single support).
    """

    name = "stepping"

    def __init__(
        self,
        rng: np.random.Generator,
        duration: float = 20.0,
        config: SteppingConfig | None = None,
        dt: float = CONTROL_DT,
        knee: float | None = None,
        kin: RobotKinematics | None = None,
    ) -> None:
        cfg = config or SteppingConfig()
        kin = kin or default_kinematics()
        n = _ticks(duration, dt)
        t = np.arange(n) * dt
        nom = nominal_stance(kin, knee)
        steps = _plan_steps(rng, cfg, nom, n, dt)
        phase, reference = _phases(steps, n, first=steps[0].side if steps else "R")
        soles = {s: _still(nom.sole_pose[s], n) for s in LEGS}
        for st in steps:
            pose, vel, acc = soles[st.side]
            swing = SwingTrajectory(
                st.start, st.landing, st.t_lift, st.t_land - st.t_lift, cfg.step_height
            )
            sl = slice(st.tick_lift, None)
            pose[sl], vel[sl], acc[sl] = swing.evaluate(t[sl])
        # Torso heading: the mean of the feet's yaw, so both hip yaws share the turn.
        yaw = [0.5 * (soles["L"][i][:, 5] + soles["R"][i][:, 5]) for i in range(3)]
        torso = tuple(np.stack([np.zeros(n), np.zeros(n), y], 1) for y in yaw)
        zmp_ref = _zmp_reference(steps, nom, cfg, t)
        gains = preview_gains(float(nom.com[2]), dt, kin.params.gravity)
        lipm = preview_control(zmp_ref, gains)
        com = tuple(
            np.concatenate([xy, np.full((n, 1), z)], 1)
            for xy, z in ((lipm.pos, nom.com[2]), (lipm.vel, 0.0), (lipm.acc, 0.0))
        )
        plan = _Plan(phase, reference, soles, torso, com)
        super().__init__(_solve(plan, kin, dt), tuple(steps))
        self.config = cfg
        self.zmp_reference = zmp_ref


def _plan_steps(
    rng: np.random.Generator, cfg: SteppingConfig, nom: NominalStance, n: int, dt: float
) -> list[Footstep]:
    """Draw the footsteps: alternating legs, random landing x, width and yaw within bounds."""
    k_ss, k_ds = round(cfg.single_support / dt), round(cfg.double_support / dt)
    k0 = max(round(cfg.initial_stand / dt), k_ds)
    k_end = n - 1 - round(cfg.final_stand / dt) - k_ds  # last touchdown no later than this
    count = 0 if k_end < k0 + k_ss else (k_end - k0 - k_ss) // (k_ss + k_ds) + 1
    if cfg.n_steps is not None:
        count = min(count, cfg.n_steps)
    side = "L" if rng.random() < 0.5 else "R"
    feet = {s: nom.sole_pose[s].copy() for s in LEGS}
    steps = []
    lo, hi = cfg.width
    for i in range(count):
        stance = feet[_OTHER[side]]
        sign = 1.0 if side == "L" else -1.0
        dx = rng.uniform(-cfg.step_length, cfg.step_length)
        x = stance[0] + dx if abs(stance[0] + dx) <= cfg.max_drift else stance[0] - dx
        w = rng.uniform(lo, hi)
        mid = stance[1] + sign * w / 2
        if abs(mid) > cfg.max_lateral_drift:  # pull the feet back towards the centre line
            w = lo if (mid > 0) == (sign > 0) else hi
        yaw = rng.uniform(-cfg.max_yaw, cfg.max_yaw)
        landing = np.array([x, stance[1] + sign * w, 0.0, 0.0, 0.0, yaw])
        k_lift = k0 + i * (k_ss + k_ds)
        steps.append(
            Footstep(
                side,
                k_lift,
                k_lift + k_ss,
                k_lift * dt,
                (k_lift + k_ss) * dt,
                feet[side].copy(),
                landing,
            )
        )
        feet[side] = landing
        side = _OTHER[side]
    return steps


def _phases(steps: list[Footstep], n: int, first: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-tick contact phase and reference leg (switching at touchdowns)."""
    phase = np.full(n, DOUBLE)
    reference = np.full(n, _LEG_CODE[_OTHER[first]])
    for st in steps:
        phase[st.tick_lift + 1 : st.tick_land] = RIGHT if st.side == "L" else LEFT
        reference[st.tick_land :] = _LEG_CODE[st.side]
    return phase, reference


def _zmp_reference(
    steps: list[Footstep], nom: NominalStance, cfg: SteppingConfig, t: np.ndarray
) -> np.ndarray:
    """Piecewise-linear ZMP reference (N, 2): sole centre in single support, linear in between."""
    feet = {s: nom.sole_pose[s][:2].copy() for s in LEGS}
    knots_t, knots = [0.0], [0.5 * (feet["L"] + feet["R"])]
    for st in steps:
        stance = feet[_OTHER[st.side]]
        knots_t += [st.t_lift - cfg.double_support, st.t_lift, st.t_land]
        knots += [knots[-1], stance, stance]
        feet[st.side] = st.landing[:2]
    if steps:
        knots_t.append(steps[-1].t_land + cfg.double_support)
        knots.append(0.5 * (feet["L"] + feet["R"]))
    knots_t.append(max(t[-1], knots_t[-1]) + 1.0)
    knots.append(knots[-1])
    kt, kv = np.array(knots_t), np.array(knots)
    return np.stack([np.interp(t, kt, kv[:, i]) for i in range(2)], 1)


def make_motion(
    name: str, rng: np.random.Generator, duration: float, **options: Any
) -> ReferenceMotion:
    """The motion called `name` ("double", "single", "stepping"); options go to its class.

    Only stepping draws from `rng`; the other two are deterministic (rng is accepted for a
    uniform call). ValueError on an unknown name.
    """
    if name == "double":
        return DoubleStance(duration, **options)
    if name == "single":
        return SingleStance(duration=duration, **options)
    if name == "stepping":
        return Stepping(rng, duration, **options)
    raise ValueError(f"unknown motion {name!r}; choose one of {', '.join(MOTIONS)}")
