"""Flat-foot task model: task states and the joint mapping B in the platform frame (Eq. 12–13).

Task states and B come from a kinematic model whose reference stance sole sits flat on the
platform at its planned place (platform pose from the platform, joint angles from the servo
commands), never from the measured full-body world state — a tipping foot must not leak into the
CoM/ZMP rows (positive feedback; docs/design.md#task-model). Rotational rows are angular
velocities/accelerations (small-angle stand-ins for the Euler-angle rates of Table 2); rotational
errors are rotation vectors. Drift terms J̇θ̇ (a row's value at θ̈ = 0 with the reference sole
held still) are the rows' offsets; the single-stance swing-foot rows have none.

Inertial quantities (CoM velocity, angular momentum, ZMP) include the platform's own motion, so
the balance formulas act on what gravity and the platform do to the robot, not on motion relative
to a moving floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from gss.control.actions import COM, FORCE, JOINT, MOMENT, N_ACTIONS, SWING, TORSO, ZMP
from robot_io import lapack
from robot_io.frames import (
    cross3,
    euler321_motion_one,
)
from robot_io.kinematics import RobotKinematics
from robot_io.robot_model import BASE_LINK, LEGS, SOLE_LINKS

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class PlatformKinematics:
    """The platform's motion in its own axes: what a point fixed to it feels."""

    rot: np.ndarray  # platform-to-world rotation R_P
    omega: np.ndarray  # angular velocity, platform axes
    alpha: np.ndarray  # angular acceleration, platform axes
    v_origin: np.ndarray  # origin velocity, platform axes
    a_origin: np.ndarray  # origin acceleration, platform axes
    gravity: np.ndarray  # gravity vector, platform axes

    @classmethod
    def from_state(
        cls, pose: np.ndarray, vel: np.ndarray, acc: np.ndarray, g: float
    ) -> PlatformKinematics:
        rot, omega_w, alpha_w = euler321_motion_one(pose[3:], vel[3:], acc[3:])
        return cls(
            rot,
            rot.T @ omega_w,
            rot.T @ alpha_w,
            rot.T @ vel[:3],
            rot.T @ acc[:3],
            rot.T @ np.array([0.0, 0.0, -g]),
        )

    @classmethod
    def at_rest(cls, g: float) -> PlatformKinematics:
        z = np.zeros(3)
        return cls(np.eye(3), z, z, z, z, np.array([0.0, 0.0, -g]))

    def point_velocity(self, r: np.ndarray) -> np.ndarray:
        return self.v_origin + cross3(self.omega, r)

    def point_acceleration(self, r: np.ndarray, v_rel: np.ndarray) -> np.ndarray:
        """Acceleration a point at r moving at v_rel (platform frame) gets from the platform:
        a_O + α × r + ω × (ω × r) + 2 ω × v_rel, summed in that order. Written out in scalars
        (a tick calls it for the CoM): the same arithmetic as the vector form, without its
        four cross3 calls and three array additions."""
        ax, ay, az = self.a_origin.tolist()
        lx, ly, lz = self.alpha.tolist()
        wx, wy, wz = self.omega.tolist()
        rx, ry, rz = r.tolist()
        vx, vy, vz = v_rel.tolist()
        cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx  # ω × r
        return np.array(
            [
                ax + (ly * rz - lz * ry) + (wy * cz - wz * cy) + 2.0 * (wy * vz - wz * vy),
                ay + (lz * rx - lx * rz) + (wz * cx - wx * cz) + 2.0 * (wz * vx - wx * vz),
                az + (lx * ry - ly * rx) + (wx * cy - wy * cx) + 2.0 * (wx * vy - wy * vx),
            ]
        )


@dataclass
class TaskState:
    """Everything one tick of a controller needs, from one pass through pinocchio."""

    B: np.ndarray  # (35, 12) joint mapping: q_j = b_j · θ̈ (+ offset)
    offset: np.ndarray  # (35,) value of each action at θ̈ = 0 (ZMP rows; 0 for the others)
    torso_pos: np.ndarray  # torso origin, platform frame
    torso_rot: np.ndarray  # torso-to-platform rotation
    torso_vel: np.ndarray  # (6,) linear, angular, platform frame (relative)
    swing_pos: np.ndarray  # swing sole: relative to torso (single) or ref sole (double)
    swing_rot: np.ndarray
    swing_vel: np.ndarray  # (6,) in the same frame as the pose
    com: np.ndarray  # platform frame
    com_vel_rel: np.ndarray
    com_vel: np.ndarray  # inertial (includes the platform's motion), platform axes
    com_acc_induced: np.ndarray  # acceleration the platform imposes on the CoM
    ang_momentum: np.ndarray  # inertial angular momentum about the CoM, platform axes
    ang_momentum_rate_induced: np.ndarray
    zmp_static: np.ndarray  # (2,) ZMP if θ̈ = 0, platform frame
    com_ground: np.ndarray  # (2,) CoM projected along gravity onto the platform plane
    gravity_normal: float  # effective normal gravity on the platform plane
    mass: float
    double_stance: bool


class TaskModel:
    """Computes task states and B for a joint configuration on the platform."""

    def __init__(self, kin: RobotKinematics) -> None:
        self.kin = kin
        m = kin.model
        self.model, self.data = m, m.createData()
        self.mass = kin.total_mass
        self.g = kin.params.gravity
        self.vj = _as_slice(kin.joint_v_idx)  # a view where the indices are a run (they are)
        self.sole_fid = {leg: m.getFrameId(SOLE_LINKS[leg]) for leg in LEGS}
        self.torso_fid = m.getFrameId(BASE_LINK)
        # made once and copied each tick (a copy costs less than building them)
        self._q0 = kin.configuration(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(12))
        self._jq = _as_slice(kin.joint_q_idx)
        self._b0 = np.zeros((N_ACTIONS, 12))
        self._b0[JOINT] = np.eye(12)  # the single-joint rows of B

    def update(
        self,
        joints: np.ndarray,
        joint_vel: np.ndarray,
        stance: tuple[str, ...],
        ref_sole: pin.SE3,
        platform: PlatformKinematics,
    ) -> TaskState:
        """Task states and B with the first stance sole flat at `ref_sole` (platform frame)."""
        model, data = self.model, self.data
        ref = stance[0]
        other = "R" if ref == "L" else "L"
        double = len(stance) == 2
        # Place the base so the reference sole is exactly at its planned pose.
        q = self._q0.copy()
        q[self._jq] = joints
        pin.framesForwardKinematics(model, data, q)
        base = ref_sole * data.oMf[self.sole_fid[ref]].inverse()
        q[:7] = pin.SE3ToXYZQUAT(base)  # translation, then Quaternion(rotation).coeffs()
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        j_ref = pin.getFrameJacobian(model, data, self.sole_fid[ref], LWA)
        j_oth = pin.getFrameJacobian(model, data, self.sole_fid[other], LWA)
        j_tor = pin.getFrameJacobian(model, data, self.torso_fid, LWA)
        j_com = pin.jacobianCenterOfMass(model, data, q, False)
        ag = pin.computeCentroidalMap(model, data, q)
        vj = self.vj
        # Base twist induced by the joints with the reference sole fixed: v_b = N θ̇.
        base_inv = lapack.inv(j_ref[:, :6])  # used twice: velocities and drift
        n_map = -base_inv @ j_ref[:, vj]

        # Rows with the reference sole held still, J_b N + J_θ: torso, CoM, angular momentum
        # and (double stance) the second sole relative to the reference sole, as one product
        # (each row's numbers are those of its own product: tests/test_task_model.py).
        held = (j_tor, j_com, ag[3:], j_oth) if double else (j_tor, j_com, ag[3:])
        stacked = np.concatenate(held)
        rows = stacked[:, :6] @ n_map + stacked[:, vj]
        jt, jc, jl = rows[:6], rows[6:9], rows[9:12]
        torso = data.oMf[self.torso_fid]
        if double:
            sole_rel = ref_sole.inverse() * data.oMf[self.sole_fid[other]]
            rot_s = ref_sole.rotation
            js = _rotate_rows(rot_s.T, rows[12:])
            swing_pose = sole_rel
        else:
            rt = torso.rotation  # swing sole relative to the torso, torso axes
            js = _rotate_rows(rt.T, j_oth[:, vj])
            swing_pose = torso.inverse() * data.oMf[self.sole_fid[other]]

        # Drift: accelerations at θ̈ = 0 with the reference sole held still (J_ref a = −J̇v).
        v = np.zeros(model.nv)
        v[:6] = n_map @ joint_vel
        v[vj] = joint_vel
        a = np.zeros(model.nv)
        pin.forwardKinematics(model, data, q, v, a)
        sole_drift = pin.getFrameClassicalAcceleration(model, data, self.sole_fid[ref], LWA)
        a[:6] = -base_inv @ sole_drift.vector
        pin.forwardKinematics(model, data, q, v, a)
        torso_drift = pin.getFrameClassicalAcceleration(model, data, self.torso_fid, LWA).vector
        other_drift = pin.getFrameClassicalAcceleration(
            model, data, self.sole_fid[other], LWA
        ).vector
        pin.centerOfMass(model, data, q, v, a)
        com_drift = data.acom[0].copy()
        lrate_drift = pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a).angular

        com = data.com[0].copy()
        com_vel_rel = jc @ joint_vel
        # Inertial momentum: the platform carries the robot as a rigid body plus the joint motion.
        rb = torso.rotation
        v_plat_torso = platform.point_velocity(torso.translation)
        base_rigid = np.concatenate([rb.T @ v_plat_torso, rb.T @ platform.omega])
        h_rigid = ag[:, :6] @ base_rigid
        com_vel = com_vel_rel + h_rigid[:3] / self.mass
        ang = jl @ joint_vel + h_rigid[3:]
        inertia_locked = ag[3:, 3:6] @ rb.T  # angular momentum per platform angular velocity
        acc_ind = platform.point_acceleration(com, com_vel_rel)
        lrate_ind = inertia_locked @ platform.alpha

        # ZMP on the platform plane, linearised in θ̈ (docs/design.md#task-model): x carries
        # −L̇_y/(m g), y carries +L̇_x/(m g); g is the effective normal gravity including the
        # platform.
        g_vec = platform.gravity - acc_ind  # what the robot "feels" at its CoM
        g_n = max(-g_vec[2], 1e-3)
        zc = com[2]
        mg = self.mass * g_n
        b = self._b0.copy()
        b[TORSO] = jt
        b[SWING] = js
        b[COM] = jc
        b[FORCE] = self.mass * jc
        b[MOMENT] = jl
        b[ZMP[0]] = -(zc / g_n) * jc[0] - jl[1] / mg
        b[ZMP[1]] = -(zc / g_n) * jc[1] + jl[0] / mg
        offset = np.zeros(N_ACTIONS)
        offset[TORSO] = torso_drift
        if double:
            offset[SWING] = _rotate_rows(rot_s.T, other_drift)
        offset[COM] = com_drift
        offset[FORCE] = self.mass * com_drift
        offset[MOMENT] = lrate_drift
        zmp_static = np.array(
            [
                com[0] + zc * g_vec[0] / g_n - lrate_ind[1] / mg,
                com[1] + zc * g_vec[1] / g_n + lrate_ind[0] / mg,
            ]
        )
        offset[ZMP] = zmp_static + np.array(
            [
                -(zc / g_n) * com_drift[0] - lrate_drift[1] / mg,
                -(zc / g_n) * com_drift[1] + lrate_drift[0] / mg,
            ]
        )
        com_ground = com[:2] + zc * g_vec[:2] / g_n
        return TaskState(
            B=b,
            offset=offset,
            torso_pos=torso.translation.copy(),
            torso_rot=torso.rotation.copy(),
            torso_vel=jt @ joint_vel,
            swing_pos=swing_pose.translation.copy(),
            swing_rot=swing_pose.rotation.copy(),
            swing_vel=js @ joint_vel,
            com=com,
            com_vel_rel=com_vel_rel,
            com_vel=com_vel,
            com_acc_induced=acc_ind,
            ang_momentum=ang,
            ang_momentum_rate_induced=lrate_ind,
            zmp_static=zmp_static,
            com_ground=com_ground,
            gravity_normal=g_n,
            mass=self.mass,
            double_stance=double,
        )


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """The slice that selects the same entries as the index array `idx` when they are a run
    of consecutive indices (a view instead of a copy per use), else `idx` itself."""
    idx = np.asarray(idx)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def _rotate_rows(r: np.ndarray, j: np.ndarray) -> np.ndarray:
    """[r j_lin; r j_ang] of (6, n) rows or a 6-vector: a twist's rows, or a twist, taken into
    other axes (without stacking two products)."""
    out = np.empty(j.shape)
    np.matmul(r, j[:3], out=out[:3])
    np.matmul(r, j[3:], out=out[3:])
    return out


def rotation_error(r_desired: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotation vector taking r to r_desired, in the frame both are expressed in."""
    return pin.log3(r_desired @ r.T)


__all__ = ["PlatformKinematics", "TaskModel", "TaskState", "rotation_error"]
