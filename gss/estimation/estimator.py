"""The state estimator: sensor readings and platform state in, the 113 system variables out.

Inputs are what a real robot has: encoders, torso gyro, the two sole F/T sensors, and the
platform state the platform publishes. Never ground truth.

Per tick:
1. Flat-foot kinematics (pinocchio): torso, soles and CoM relative to the support frame Σ_S,
   assuming the reference stance sole lies flat at its nominal place (docs/design.md#estimation).
2. ZMP, contact force and moment from the F/T wrenches on those kinematic sole poses.
3. Torso attitude: gyro integration corrected by the flat-foot attitude R_P · R_S,T, down-weighted
   as the flip evidence grows (ZMP at the support-zone edge, attitude residual growing). The flip
   θ_S is the rotation between the two, relative to the platform.
4. Horizontal CoM: LIPM Kalman filters fusing the kinematic CoM and the ZMP.
5. Rates and accelerations of joints, torso, swing foot, CoM height and flip: one vectorised
   g-h-k differentiator.

Non-finite sensor values are replaced by the last good ones (and counted in `fault_counts`);
the returned vector is always finite.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from gss.catalog import CONTROL_DT
from gss.estimation.attitude import AttitudeFilter
from gss.estimation.com_filter import LipmFilter
from gss.estimation.differentiator import Differentiator, wrap_angle
from gss.estimation.system_variables import GROUPS, N_VARIABLES
from robot_io.contact import SupportZone
from robot_io.frames import (
    euler321_from_matrix_scalar,
    euler321_matrix_scalar,
    euler_rates_to_omega_alpha_scalar,
    skew,
    yaw_matrix,
)
from robot_io.kinematics import RobotKinematics, standing_posture
from robot_io.robot_model import LEGS, RobotParams, load_params

# What the estimator accepts (duck-typed, so messages, readings and plain arrays all serve):
PlatformStateLike = Any  # an object with .pose (.vel, .acc), a (pose, vel, acc) array, a pose
SensorsLike = Any  # a SensorReading or a mapping of its fields

# Differentiator channel layout: joints, torso pose, swing-foot pose, CoM height, flip.
_J, _T, _F, _CZ, _FL = slice(0, 12), slice(12, 18), slice(18, 24), 24, slice(25, 27)
_N_DIFF = 27
# Input vector layout (`Estimator._inputs`): which fault counter each part feeds.
_N_INPUT = 45
_INPUT_PARTS = {
    "joint_pos": slice(0, 12),
    "gyro": slice(12, 15),
    "ft": slice(15, 27),
    "platform": slice(27, 45),
}


@dataclass
class EstimatorConfig:
    """Tuning of the estimator (all SI; standard deviations unless said otherwise)."""

    # Differentiator fading-memory factors (memory ≈ 1 / (1 − θ) ticks).
    theta_joint: float = 0.5
    theta_pose: float = 0.5
    theta_flip: float = 0.5
    # Attitude filter. Gyro noise and bias spread: None takes the robot's (RobotParams.sensors).
    gyro_noise: float | None = None
    gyro_bias_sigma: float | None = None
    gyro_bias_walk: float = 1e-4
    kinematic_attitude_noise: float = 2e-3
    attitude_process_floor: float = 2e-5
    # Flip evidence: the kinematic attitude loses weight as the measured ZMP nears the
    # support-zone edge (full weight above `margin_high`, none below `margin_low`) and as the
    # attitude residual grows past `residual_deadband` (halved `residual_scale` beyond it).
    margin_low: float = 0.004
    margin_high: float = 0.015
    residual_deadband: float = math.radians(0.3)
    residual_scale: float = math.radians(1.0)
    # LIPM CoM filter (tuned on table9-row1 episodes with platform impacts: the CoM velocity
    # error depends on the ratio accel / kinematic noise, ~1000 s⁻² was best).
    com_kinematic_noise: float = 1e-3
    zmp_noise: float = 3e-3
    lipm_accel_noise: float = 1.0
    zmp_rate: float = 2.0
    # A ZMP needs at least this fraction of the weight as normal force.
    min_normal_fraction: float = 0.2
    # Fixed-gain Kalman steps while nothing changes (see AttitudeFilter, LipmFilter).
    steady_state_gains: bool = True


def _platform_arrays(
    platform_state: PlatformStateLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pose, vel, acc) from a PlatformState-like object, a (pose, vel, acc) tuple or a pose."""
    if platform_state is None:
        return np.zeros(6), np.zeros(6), np.zeros(6)
    if hasattr(platform_state, "pose"):
        return (
            np.asarray(platform_state.pose, float),
            np.asarray(getattr(platform_state, "vel", np.zeros(6)), float),
            np.asarray(getattr(platform_state, "acc", np.zeros(6)), float),
        )
    arr = np.asarray(platform_state, float)
    if arr.shape == (6,):
        return arr, np.zeros(6), np.zeros(6)
    if arr.shape == (3, 6):
        return arr[0], arr[1], arr[2]
    raise ValueError(f"platform state must be a pose (6,) or (pose, vel, acc), got {arr.shape}")


def _sensor_arrays(reading: SensorsLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(joint_pos (12,), gyro (3,), ft (2, 6)) from a SensorReading or a mapping of its fields
    (``ft`` as (2, 6), or ``ft_left`` and ``ft_right``)."""
    if hasattr(reading, "joint_pos"):
        return (
            np.asarray(reading.joint_pos, float),
            np.asarray(reading.gyro, float),
            np.asarray(reading.ft, float).reshape(2, 6),
        )
    if isinstance(reading, Mapping):
        if "ft" in reading:
            ft = np.asarray(reading["ft"], float).reshape(2, 6)
        else:
            ft = np.stack(
                [np.asarray(reading["ft_left"], float), np.asarray(reading["ft_right"], float)]
            )
        return np.asarray(reading["joint_pos"], float), np.asarray(reading["gyro"], float), ft
    raise TypeError(f"a sensor reading or a mapping of its fields, not {type(reading).__name__}")


class Estimator:
    """Sensor-only estimate of the system variables x (113) and the intermediate states.

    Call `reset(...)` at the start of an episode, then `update(...)` once per control tick with
    that tick's reading and the platform state at the same instant. Attributes after an update:
    `x`; `torso_rotation` (world ← torso, IMU filter), `torso_attitude` (its Euler angles),
    `torso_rate` (world ω), `torso_rate_body`, `gyro_bias`; `torso_in_support` (flat-foot
    SE3 in Σ_S); `com`, `com_vel`, `com_acc`, `com_kinematic` (Σ_S); `zmp` (the row of x: the
    measured ZMP, or the filter's while no foot carries load), `zmp_measured`, `zmp_filtered`,
    `normal_force`, `support_margin` (ZMP inside the support zone, m; < 0 outside),
    `support_zone`; `flip`, `flip_rate`, `kinematic_weight` (trust in the flat-foot attitude,
    0 while the support zone flips); `force`, `moment` (Σ_S axes); `support_rotation`
    (world ← Σ_S, with the flip), `support_origin` (world); `fault_counts`.

    `update` accepts a `SensorReading`, a mapping with `joint_pos`, `gyro` and `ft` (or
    `ft_left` / `ft_right`), or the flat `robot/sensors` schema vector.
    """

    def __init__(
        self,
        model: RobotParams | RobotKinematics | None = None,
        dt: float = CONTROL_DT,
        config: EstimatorConfig | None = None,
    ) -> None:
        if isinstance(model, RobotKinematics):
            self.kin = model.with_own_data()  # the giver's pinocchio passes never touch ours
        else:
            self.kin = RobotKinematics(model or load_params())
        self.params = self.kin.params
        self.dt = float(dt)
        self.config = cfg = config or EstimatorConfig()
        sens = self.params.sensors
        self.mass = self.kin.total_mass
        self.gravity = self.params.gravity
        self._model, self._data = self.kin.model, self.kin.data
        self._sole_fid = [self.kin.sole_frame_ids[leg] for leg in LEGS]
        self._q = self.kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(12))
        self._jq = self.kin.joint_q_idx
        self._corners = self.params.sole_corners_local()
        self.attitude = AttitudeFilter(
            self.dt,
            gyro_noise=sens.gyro_noise if cfg.gyro_noise is None else cfg.gyro_noise,
            bias_sigma=sens.gyro_bias_sigma if cfg.gyro_bias_sigma is None else cfg.gyro_bias_sigma,
            bias_walk=cfg.gyro_bias_walk,
            kinematic_noise=cfg.kinematic_attitude_noise,
            process_floor=cfg.attitude_process_floor,
            steady_state=cfg.steady_state_gains,
        )
        self.lipm = LipmFilter(
            self.dt,
            cfg.com_kinematic_noise,
            cfg.zmp_noise,
            cfg.lipm_accel_noise,
            cfg.zmp_rate,
            steady_state=cfg.steady_state_gains,
        )
        theta = np.empty(_N_DIFF)
        theta[_J] = cfg.theta_joint
        theta[_T] = theta[_F] = theta[_CZ] = cfg.theta_pose
        theta[_FL] = cfg.theta_flip
        angular = np.zeros(_N_DIFF, bool)
        angular[15:18] = angular[21:24] = angular[_FL] = True
        self._angular = angular
        self.diff = Differentiator(_N_DIFF, self.dt, theta, angular)
        self._nominal_joints = standing_posture(self.kin)
        self._fn_min = cfg.min_normal_fraction * self.mass * self.gravity
        self.reset()

    # ------------------------------------------------------------------------------ reset

    def reset(
        self,
        platform_state: PlatformStateLike = None,
        stance: tuple[str, ...] = ("L", "R"),
        reading: SensorsLike | None = None,
        support_origin: np.ndarray | None = None,
        reference_yaw: float = 0.0,
    ) -> np.ndarray | None:
        """Forget everything; the next update (or `reading`, if given) initialises the filters.

        `support_origin` is the support-zone centre in the platform frame (x, y; default the
        platform centre, where the plant puts the robot) and only enters the frame-acceleration
        terms; `reference_yaw` is the yaw of the reference sole relative to the platform.
        Returns x for `reading` when one is given.
        """
        self._check_stance(stance)
        self.stance = tuple(stance)
        self._arm_p = np.zeros(3)  # Σ_S origin in the platform frame
        if support_origin is not None:
            self._arm_p[:2] = np.asarray(support_origin, float)[:2]
        self._ref_yaw = float(reference_yaw)
        self._initialised = False
        pose, vel, acc = _platform_arrays(platform_state)
        self._good = np.nan_to_num(
            np.concatenate((self._nominal_joints, np.zeros(15), pose, vel, acc))
        )
        self.fault_counts = {"joint_pos": 0, "gyro": 0, "ft": 0, "platform": 0, "state": 0}
        self.x = np.zeros(N_VARIABLES)
        self.com_vel = np.zeros(3)
        self.ticks = 0
        if reading is not None:
            return self.update(reading, pose, vel, acc, stance)
        return None

    @staticmethod
    def _check_stance(stance: tuple[str, ...]) -> None:
        if not stance or not set(stance) <= set(LEGS) or len(set(stance)) != len(stance):
            raise ValueError(f"stance must be a non-empty subset of {LEGS}, got {stance!r}")

    # ------------------------------------------------------------------------------ inputs

    def _inputs(self, reading, pose, vel, acc) -> tuple[np.ndarray, ...]:
        """Sensor and platform arrays with non-finite entries replaced by the last good ones.

        Everything goes into one private vector (also the copy kept as "last good"), so the
        common all-finite path is a single test; substitution and counting only when it fails.
        """
        joints, gyro, ft = _sensor_arrays(reading)
        flat = np.concatenate((joints, gyro, ft.ravel(), pose, vel, acc))
        if flat.shape != (_N_INPUT,):
            raise ValueError(
                f"expected 12 joints, 3 gyro, 2×6 F/T and 3×6 platform values, "
                f"got {flat.size} values"
            )
        if not np.isfinite(flat).all():
            ok = np.isfinite(flat)
            for key, part in _INPUT_PARTS.items():
                if not ok[part].all():
                    self.fault_counts[key] += 1
            flat = np.where(ok, flat, self._good)
        self._good = flat
        return (
            flat[0:12],
            flat[12:15],
            flat[15:27].reshape(2, 6),
            flat[27:33],
            flat[33:39],
            flat[39:45],
        )

    # ------------------------------------------------------------------------------ kinematics

    def _forward(self, joints: np.ndarray) -> tuple[pin.SE3, pin.SE3, np.ndarray]:
        """Sole poses (L, R) in the torso frame and the CoM in it: one pinocchio pass.

        The SE3s are pinocchio's own and change on the next pass; copy what must outlive a tick.
        """
        q = self._q
        q[self._jq] = joints
        com = pin.centerOfMass(self._model, self._data, q)
        pin.updateFramePlacements(self._model, self._data)
        omf = self._data.oMf
        return omf[self._sole_fid[0]], omf[self._sole_fid[1]], com

    def _build_support(self, soles: tuple[pin.SE3, pin.SE3], r_s_ref: np.ndarray) -> None:
        """Σ_S from the current kinematics: centre of the stance soles, reference sole flat."""
        ref = LEGS.index(self.stance[0])
        self._ref, self._swing = ref, 1 - ref
        inv_ref = soles[ref].inverse()
        mid = np.mean(
            [(inv_ref * soles[LEGS.index(leg)]).translation for leg in self.stance], axis=0
        )
        mid[2] = 0.0
        self._T_s_ref = pin.SE3(r_s_ref, -r_s_ref @ mid)
        t_st = self._torso_in_support(soles)
        corners = []
        for leg in self.stance:
            t = t_st * soles[LEGS.index(leg)]
            corners.append(t.translation + self._corners @ t.rotation.T)
        self.support_zone = SupportZone(np.concatenate(corners)[:, :2])

    def _torso_in_support(self, soles: tuple[pin.SE3, pin.SE3]) -> pin.SE3:
        """Flat-foot torso pose in Σ_S: T_S,T = T_S,ref · (T_T,ref)⁻¹."""
        return self._T_s_ref * soles[self._ref].inverse()

    def _poses(self, soles, com_t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Torso pose (Σ_S), swing-foot pose (Σ_T) and CoM (Σ_S) for the current support frame."""
        t_st = self._torso_in_support(soles)
        swing = soles[self._swing]
        torso = np.concatenate([t_st.translation, euler321_from_matrix_scalar(t_st.rotation)])
        foot = np.concatenate([swing.translation, euler321_from_matrix_scalar(swing.rotation)])
        return torso, foot, t_st.act(com_t)

    def _change_stance(self, stance: tuple[str, ...], soles, com_t) -> None:
        """New support frame, with the filters moved into it so no jump shows as a rate."""
        old_torso, old_foot, old_com = self._poses(soles, com_t)
        # Keep Σ_S's axes those of the platform: the new reference sole keeps the yaw it has now.
        new_ref = soles[LEGS.index(stance[0])]
        yaw = euler321_from_matrix_scalar((self._torso_in_support(soles) * new_ref).rotation)[2]
        self.stance = tuple(stance)
        self._build_support(soles, yaw_matrix(yaw))
        new_torso, new_foot, new_com = self._poses(soles, com_t)
        shift = np.zeros(_N_DIFF)
        shift[_T] = new_torso - old_torso
        shift[_F] = new_foot - old_foot
        shift[_CZ] = new_com[2] - old_com[2]
        shift[self._angular] = wrap_angle(shift[self._angular])
        self.diff.shift(shift)
        self.lipm.shift(new_com[:2] - old_com[:2])

    # ------------------------------------------------------------------------------ update

    def update(
        self,
        reading: SensorsLike,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        stance: tuple[str, ...] | None = None,
    ) -> np.ndarray:
        """One control tick. Returns x (113,), always finite; also kept in `self.x`."""
        cfg = self.config
        joints, gyro, ft, pose, vel, acc = self._inputs(
            reading, platform_pose, platform_vel, platform_acc
        )

        sole_l, sole_r, com_t = self._forward(joints)
        soles = (sole_l, sole_r)
        first = not self._initialised
        if first:
            if stance is not None:
                self._check_stance(tuple(stance))
                self.stance = tuple(stance)
            self._build_support(soles, yaw_matrix(self._ref_yaw))
        elif stance is not None and tuple(stance) != self.stance:
            self._check_stance(tuple(stance))
            self._change_stance(tuple(stance), soles, com_t)

        # Flat-foot kinematics in Σ_S.
        t_st = self._torso_in_support(soles)
        r_st = t_st.rotation
        com_kin = t_st.act(com_t)
        t_sl, t_sr = t_st * sole_l, t_st * sole_r

        # Contact wrench in Σ_S about its origin; ZMP on the support plane z_S = 0.
        wrench = t_sl.act(pin.Force(ft[0])) + t_sr.act(pin.Force(ft[1]))
        force_c, tau_o = wrench.linear, wrench.angular
        fn = float(force_c[2])
        zmp_ok = fn > self._fn_min
        if zmp_ok:
            zmp_meas = np.array([-tau_o[1] / fn, tau_o[0] / fn])
            margin = self.support_zone.margin(zmp_meas)
        else:
            zmp_meas = com_kin[:2].copy() if first else self.lipm.zmp
            margin = -1.0

        # Platform; attitude and flip.
        r_p = euler321_matrix_scalar(pose[3:])
        omega_p, alpha_p = euler_rates_to_omega_alpha_scalar(pose[3:], vel[3:], acc[3:])
        r_kin = r_p @ r_st  # the torso attitude if the support zone lies flat
        att = self.attitude
        if first:
            att.reset(r_kin)
            weight = 1.0
        else:
            att.predict(gyro)
            resid = att.residual(r_kin)
            w_zmp = (margin - cfg.margin_low) / (cfg.margin_high - cfg.margin_low)
            w_zmp = min(max(w_zmp, 0.0), 1.0) if zmp_ok else 0.0
            excess = max(math.sqrt(float(resid @ resid)) - cfg.residual_deadband, 0.0)
            weight = w_zmp / (1.0 + (excess / cfg.residual_scale) ** 2)
            att.correct(r_kin, weight, resid)
        r_flip = r_p.T @ att.rotation @ r_st.T
        flip = euler321_from_matrix_scalar(r_flip)[:2]

        # Inertial force and moment (Σ_S axes), and the acceleration of the frame at the CoM.
        r_ws = r_p @ r_flip
        g_s = -self.gravity * r_ws[2]  # world gravity in Σ_S axes
        force = force_c + self.mass * g_s
        moment = tau_o - skew(com_kin) @ force_c
        r_t = r_ws.T
        w_hat = skew(r_t @ omega_p)
        frame_acc = (
            r_t @ acc[:3]
            + skew(r_t @ alpha_p) @ com_kin
            + w_hat @ (w_hat @ com_kin + 2.0 * self.com_vel)
        )
        if self._arm_p.any():
            arm = r_p @ self._arm_p
            frame_acc += r_t @ (skew(alpha_p) @ arm + skew(omega_p) @ skew(omega_p) @ arm)

        # CoM: LIPM filters horizontally, kinematics vertically.
        z_c = max(float(com_kin[2]), 0.05)
        g_n = min(max(fn / self.mass, 0.3 * self.gravity), 3.0 * self.gravity)
        omega2 = (g_n if zmp_ok else self.gravity) / z_c
        u = g_s[:2] - frame_acc[:2]
        if first:
            self.lipm.reset(com_kin[:2], zmp_meas)
        else:
            self.lipm.step(com_kin[:2], zmp_meas, omega2, u, 1.0 if zmp_ok else 0.0, weight)

        # Rates and accelerations by filtered differentiation.
        swing = soles[self._swing]
        z = np.concatenate(
            [
                joints,
                t_st.translation,
                euler321_from_matrix_scalar(r_st),
                swing.translation,
                euler321_from_matrix_scalar(swing.rotation),
                com_kin[2:3],
                flip,
            ]
        )
        if first:
            self.diff.reset(z)
            rate = accel = np.zeros(_N_DIFF)
        else:
            _, rate, accel = self.diff.update(z)

        (cx, vx, px), (cy, vy, py) = self.lipm.states
        com = np.array([cx, cy, com_kin[2]])
        com_vel = np.array([vx, vy, rate[_CZ]])
        # The ZMP row is the measurement itself: the F/T ZMP matched the contact ZMP to 0.2 mm
        # per tick, and the filter's ZMP state lags the heel-to-toe jumps of an impact.
        zmp = zmp_meas if zmp_ok else np.array([px, py])
        com_acc = force / self.mass - frame_acc  # Newton: exact whatever the contact state
        x = np.concatenate(
            [
                joints,
                rate[_J],
                accel[_J],
                z[_T],
                rate[_T],
                accel[_T],
                z[_F],
                rate[_F],
                accel[_F],
                com,
                com_vel,
                com_acc,
                zmp,
                force,
                moment,
                flip,
                rate[_FL],
                accel[_FL],
                pose,
                vel,
                acc,
            ]
        )
        if not np.isfinite(x).all():
            self.fault_counts["state"] += 1
            x = np.where(np.isfinite(x), x, self.x)

        self._initialised = True
        self.ticks += 1
        self.x = x
        self.com, self.com_vel, self.com_acc = com, com_vel, com_acc
        self.com_kinematic = com_kin
        self.zmp, self.zmp_measured, self.zmp_filtered = zmp, zmp_meas, np.array([px, py])
        self.normal_force, self.support_margin = fn, margin
        self.flip, self.flip_rate = flip, x[GROUPS["dflip"]]
        self.kinematic_weight = weight
        self.force, self.moment = force, moment
        self.support_rotation = r_ws
        self._t_st = t_st
        return x

    # ------------------------------------------------------------------------------ views

    @property
    def torso_rotation(self) -> np.ndarray:
        """Estimated torso attitude, world ← torso."""
        return self.attitude.rotation

    @property
    def torso_attitude(self) -> np.ndarray:
        """Estimated torso attitude as 3-2-1 Euler angles in the world frame."""
        return euler321_from_matrix_scalar(self.attitude.rotation)

    @property
    def torso_rate(self) -> np.ndarray:
        """Estimated torso angular velocity, world frame."""
        return self.attitude.rate_world

    @property
    def torso_rate_body(self) -> np.ndarray:
        return self.attitude.rate_body

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.attitude.bias

    @property
    def torso_in_support(self) -> pin.SE3:
        """Flat-foot torso pose in Σ_S (rotation Σ_S ← torso, torso origin in Σ_S)."""
        return self._t_st

    @property
    def support_origin(self) -> np.ndarray:
        """Σ_S origin in the world (the nominal support-zone centre on the platform)."""
        pose = self._good[27:33]
        return pose[:3] + euler321_matrix_scalar(pose[3:]) @ self._arm_p
