"""Leg and whole-body inverse kinematics of the biped, exact and vectorised.

Each leg is hip yaw (z), roll (x), pitch (y), knee (y), ankle pitch (y), roll (x), with the hip
axes and the ankle axes intersecting, so the inverse is closed form: the hip-to-ankle vector seen
from the foot gives knee, ankle pitch and ankle roll; the remaining hip rotation gives yaw, roll
and pitch. Every function takes arrays with any leading batch shape so whole episodes are solved
in one call. The geometry is read from the pinocchio model (itself built from the one URDF), and
checked against the structure the closed form assumes, so there is still only one robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from robot_io.kinematics import RobotKinematics
from robot_io.robot_model import JOINT_KINDS, JOINT_NAMES, LEGS

Pose = pin.SE3 | tuple[np.ndarray, np.ndarray]  # (position, rotation matrix)

LEG_SLICE = {"L": slice(0, 6), "R": slice(6, 12)}
_AXES = ("JointModelRZ", "JointModelRX", "JointModelRY", "JointModelRY", "JointModelRY")
_AXES = (*_AXES, "JointModelRX")
_LIMIT_TOL = 1e-9  # rad: a solution this close to a limit counts as inside


class IKError(ValueError):
    """A target the leg cannot reach or reaches only outside its joint limits."""


@cache
def default_kinematics() -> RobotKinematics:
    """One shared pinocchio model of the packaged robot (building it costs milliseconds)."""
    return RobotKinematics.default()


@dataclass(frozen=True)
class LegGeometry:
    """The few lengths the closed-form leg inverse needs, in metres, plus the joint limits."""

    hip_offset: dict[str, np.ndarray]  # hip centre in the torso frame
    thigh: float  # hip centre to knee axis
    calf: float  # knee axis to ankle centre
    sole_offset: dict[str, np.ndarray]  # sole frame origin in the foot (ankle) frame
    lower: np.ndarray  # (12,) JOINT_NAMES order
    upper: np.ndarray

    @classmethod
    def from_kinematics(cls, kin: RobotKinematics) -> LegGeometry:
        """Read the geometry from the model and refuse a model the closed form does not fit."""
        m = kin.model
        hip, sole, thigh, calf = {}, {}, set(), set()
        for side in LEGS:
            ids = [m.getJointId(f"{side}_{kind}") for kind in JOINT_KINDS]
            for jid, shortname in zip(ids, _AXES, strict=True):
                if m.joints[jid].shortname() != shortname:
                    raise ValueError(f"{m.names[jid]}: expected {shortname}")
                if not np.allclose(m.jointPlacements[jid].rotation, np.eye(3)):
                    raise ValueError(f"{m.names[jid]}: rotated joint placement not supported")
            offsets = [m.jointPlacements[jid].translation for jid in ids]
            if any(np.linalg.norm(offsets[i]) > 0 for i in (1, 2, 5)):
                raise ValueError(f"leg {side}: hip or ankle axes do not intersect")
            if np.linalg.norm(offsets[3][:2]) > 0 or np.linalg.norm(offsets[4][:2]) > 0:
                raise ValueError(f"leg {side}: thigh or calf not along the leg axis")
            hip[side] = offsets[0].copy()
            thigh.add(-offsets[3][2])
            calf.add(-offsets[4][2])
            frame = m.frames[kin.sole_frame_ids[side]]
            if frame.parentJoint != ids[5]:
                raise ValueError(f"sole frame of leg {side} is not on the ankle roll joint")
            if not np.allclose(frame.placement.rotation, np.eye(3)):
                raise ValueError(f"sole frame of leg {side} is rotated")
            sole[side] = frame.placement.translation.copy()
        if len(thigh) != 1 or len(calf) != 1:
            raise ValueError("the two legs have different segment lengths")
        p = kin.params
        return cls(hip, thigh.pop(), calf.pop(), sole, p.lower.copy(), p.upper.copy())


@cache
def default_geometry() -> LegGeometry:
    return LegGeometry.from_kinematics(default_kinematics())


@dataclass(frozen=True)
class LegSolution:
    """Joint angles of one leg (..., 6) and, per sample, whether the target was fine."""

    side: str
    angles: np.ndarray
    reachable: np.ndarray  # bool (...): hip-ankle distance within the leg's range
    within_limits: np.ndarray  # bool (...): every angle inside its limits

    @property
    def ok(self) -> bool:
        return bool(np.all(self.reachable) and np.all(self.within_limits))

    def checked(self, geometry: LegGeometry) -> np.ndarray:
        """The angles, or IKError naming the first bad sample and what is wrong with it."""
        if self.ok:
            return self.angles
        bad = ~(self.reachable & self.within_limits)
        idx = tuple(int(i[0]) for i in np.nonzero(bad)) if bad.ndim else ()
        where = f" (sample {idx[0] if len(idx) == 1 else idx})" if idx else ""
        if not self.reachable[idx]:
            raise IKError(f"leg {self.side}: sole target out of reach{where}")
        sl = LEG_SLICE[self.side]
        lo, hi, a = geometry.lower[sl], geometry.upper[sl], self.angles[idx]
        j = int(np.argmax(np.maximum(lo - a, a - hi)))
        raise IKError(
            f"leg {self.side}: {JOINT_NAMES[sl][j]} = {np.degrees(a[j]):.2f} deg outside "
            f"[{np.degrees(lo[j]):.2f}, {np.degrees(hi[j]):.2f}] deg{where}"
        )


# The trigonometric core runs on numpy arrays (batches) or on Python floats (one pose, where
# numpy's per-call overhead would dominate): the same formulas through either namespace.
_NP = SimpleNamespace(
    atan2=np.arctan2,
    acos=np.arccos,
    asin=np.arcsin,
    cos=np.cos,
    sin=np.sin,
    hypot=np.hypot,
    clip1=lambda x: np.minimum(np.maximum(x, -1.0), 1.0),
    sign=lambda x: np.where(x < 0, -1.0, 1.0),
)
_MATH = SimpleNamespace(
    atan2=math.atan2,
    acos=math.acos,
    asin=math.asin,
    cos=math.cos,
    sin=math.sin,
    hypot=math.hypot,
    clip1=lambda x: min(max(x, -1.0), 1.0),
    sign=lambda x: -1.0 if x < 0 else 1.0,
)


def _leg_angles(r, m, a: float, b: float, xp) -> tuple:
    """(angles 6-tuple, cos knee) from the hip seen from the ankle in foot axes, r = (rx, ry, rz),
    and m = R_T^T R_S as rows of entries; a, b: thigh and calf lengths."""
    rx, ry, rz = r
    cos_knee = (rx * rx + ry * ry + rz * rz - a * a - b * b) / (2 * a * b)
    knee = xp.acos(xp.clip1(cos_knee))
    # Two roll branches differ by pi; the one with |roll| < pi/2 is the only one within limits.
    sign = xp.sign(rz)
    ankle_roll = xp.atan2(sign * ry, sign * rz)
    ankle_pitch = xp.atan2(-a * xp.sin(knee), a * xp.cos(knee) + b) - xp.atan2(
        rx, sign * xp.hypot(ry, rz)
    )
    # What is left for the hip: H = Rz(yaw) Rx(roll) Ry(pitch) = m Rx(-q6) Ry(-(q4 + q5)); only
    # five entries of H are needed.
    phi = knee + ankle_pitch
    c6, s6, cp, sp = xp.cos(ankle_roll), xp.sin(ankle_roll), xp.cos(phi), xp.sin(phi)
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    h01 = m01 * c6 - m02 * s6
    h11 = m11 * c6 - m12 * s6
    h20 = m20 * cp + (m21 * s6 + m22 * c6) * sp
    h21 = m21 * c6 - m22 * s6
    h22 = -m20 * sp + (m21 * s6 + m22 * c6) * cp
    hip_yaw = xp.atan2(-h01, h11)
    hip_roll = xp.asin(xp.clip1(h21))
    hip_pitch = xp.atan2(-h20, h22)
    return (hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll), cos_knee


def solve_leg(
    side: str,
    torso_pos: np.ndarray,
    torso_rot: np.ndarray,
    sole_pos: np.ndarray,
    sole_rot: np.ndarray,
    geometry: LegGeometry | None = None,
) -> LegSolution:
    """Closed-form angles of one leg for torso and sole poses (platform frame), never raising.

    Shapes: positions (..., 3), rotations (..., 3, 3), broadcast together. Out of reach, the
    knee is returned straight (the nearest pose) and `reachable` is False.
    """
    g = geometry or default_geometry()
    p_t, r_t = np.asarray(torso_pos, float), np.asarray(torso_rot, float)
    p_s, r_s = np.asarray(sole_pos, float), np.asarray(sole_rot, float)
    hip = p_t + r_t @ g.hip_offset[side]
    ankle = p_s - r_s @ g.sole_offset[side]
    m = np.swapaxes(r_t, -1, -2) @ r_s
    batch = np.broadcast_shapes(hip.shape[:-1], ankle.shape[:-1], m.shape[:-2])
    if math.prod(batch) == 1:  # one pose (perhaps with batch axes of length 1)
        r = (hip - ankle).reshape(3) @ r_s.reshape(3, 3)
        angles, cos_knee = _leg_angles(r.tolist(), m.reshape(3, 3).tolist(), g.thigh, g.calf, _MATH)
        angles, cos_knee = np.array(angles).reshape(*batch, 6), np.full(batch, cos_knee)
    else:
        r = np.einsum("...ji,...j->...i", r_s, hip - ankle)
        rows = [[m[..., i, j] for j in range(3)] for i in range(3)]
        cols = (r[..., 0], r[..., 1], r[..., 2])
        angles, cos_knee = _leg_angles(cols, rows, g.thigh, g.calf, _NP)
        angles = np.stack(np.broadcast_arrays(*angles), axis=-1)
    reachable = np.abs(cos_knee) <= 1 + 1e-12
    sl = LEG_SLICE[side]
    within = np.all((angles >= g.lower[sl] - _LIMIT_TOL) & (angles <= g.upper[sl] + _LIMIT_TOL), -1)
    return LegSolution(side, angles, reachable, within & reachable)


def as_pos_rot(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(position, rotation matrix) from a pin.SE3 or a (position, rotation) pair."""
    if isinstance(pose, pin.SE3):
        return pose.translation.copy(), pose.rotation.copy()
    pos, rot = pose
    return np.asarray(pos, float), np.asarray(rot, float)


def leg_ik(
    side: str, torso_pose: Pose, sole_pose: Pose, geometry: LegGeometry | None = None
) -> np.ndarray:
    """The 6 angles of leg `side` (hip yaw … ankle roll); IKError when unreachable or off-limits.

    Poses are pin.SE3 or (position, rotation) pairs in the platform frame, batched or not.
    """
    g = geometry or default_geometry()
    sol = solve_leg(side, *as_pos_rot(torso_pose), *as_pos_rot(sole_pose), geometry=g)
    return sol.checked(g)


def whole_body_ik(
    torso_pose: Pose,
    left_sole_pose: Pose,
    right_sole_pose: Pose,
    geometry: LegGeometry | None = None,
) -> np.ndarray:
    """The 12 joint angles (JOINT_NAMES order) putting both soles at their targets."""
    return np.concatenate(
        [
            leg_ik("L", torso_pose, left_sole_pose, geometry),
            leg_ik("R", torso_pose, right_sole_pose, geometry),
        ],
        axis=-1,
    )


def _whole_body(
    torso_pos: np.ndarray, torso_rot: np.ndarray, soles: dict, geometry: LegGeometry
) -> np.ndarray:
    sols = [solve_leg(s, torso_pos, torso_rot, *soles[s], geometry=geometry) for s in LEGS]
    return np.concatenate([sol.checked(geometry) for sol in sols], axis=-1)


def configurations(
    kin: RobotKinematics, torso_pos: np.ndarray, torso_rot: np.ndarray, joints: np.ndarray
) -> np.ndarray:
    """Pinocchio configurations (N, nq) for N torso poses and joint vectors."""
    torso_pos = np.atleast_2d(torso_pos)
    n = torso_pos.shape[0]
    q = np.zeros((n, kin.model.nq))
    q[:, :3] = torso_pos
    rot = np.broadcast_to(torso_rot, (n, 3, 3))
    if n <= 16:  # scipy's batch conversion costs ~100 µs however small the batch
        q[:, 3:7] = [pin.Quaternion(r).coeffs() for r in rot]
    else:
        q[:, 3:7] = Rotation.from_matrix(rot).as_quat()
    q[:, kin.joint_q_idx] = np.atleast_2d(joints)
    return q


def com_batch(
    kin: RobotKinematics, torso_pos: np.ndarray, torso_rot: np.ndarray, joints: np.ndarray
) -> np.ndarray:
    """Whole-body CoM (N, 3) from pinocchio, one call per sample (≈ 2 µs each)."""
    q = configurations(kin, torso_pos, torso_rot, joints)
    model, data = kin.model, kin.data
    return np.array([pin.centerOfMass(model, data, qi, False) for qi in q])


def com_sensitivity(
    kin: RobotKinematics, torso_pos: np.ndarray, torso_rot: np.ndarray, joints: np.ndarray
) -> np.ndarray:
    """d(CoM)/d(torso position) (3×3) with both soles and the torso attitude held.

    A torso shift δp (world) is a body-frame base velocity Rᵀδp; each leg then moves by
    δθ = −J_leg⁻¹ J_base Rᵀδp to keep its sole still, and the CoM by the CoM Jacobian of both.
    """
    model, data = kin.model, kin.data
    q = configurations(kin, torso_pos, torso_rot, joints)[0]
    jc = pin.jacobianCenterOfMass(model, data, q, False).copy()
    pin.computeJointJacobians(model, data, q)
    g = jc[:, :3].copy()
    for side in LEGS:
        cols = kin.joint_v_idx[LEG_SLICE[side]]
        js = pin.getFrameJacobian(model, data, kin.sole_frame_ids[side], pin.LOCAL_WORLD_ALIGNED)
        g -= jc[:, cols] @ np.linalg.solve(js[:, cols], js[:, :3])
    return g @ np.asarray(torso_rot).T


def torso_pose_for_com(
    com_target: np.ndarray,
    torso_rot: np.ndarray,
    left_sole_pose: Pose,
    right_sole_pose: Pose,
    kin: RobotKinematics | None = None,
    tol: float = 1e-10,
    max_iter: int = 30,
) -> tuple[np.ndarray, np.ndarray]:
    """Torso positions (N, 3) and joint angles (N, 12) putting the whole-body CoM at the target.

    The CoM depends on the legs' angles, which depend on the torso position, so iterate IK and
    pinocchio's CoM: Newton on the first sample (exact sensitivity, `com_sensitivity`), then every
    sample from that sample's torso-to-CoM offset with the same sensitivity — a few iterations
    for a whole episode. IKError if a target cannot be met, RuntimeError if it does not converge.
    """
    kin = kin or default_kinematics()
    g = default_geometry() if kin is default_kinematics() else LegGeometry.from_kinematics(kin)
    target = np.atleast_2d(np.asarray(com_target, float))
    n = target.shape[0]
    rot = np.broadcast_to(np.asarray(torso_rot, float), (n, 3, 3))
    soles = {}
    for side, pose in zip(LEGS, (left_sole_pose, right_sole_pose), strict=True):
        pos, r = as_pos_rot(pose)
        soles[side] = (np.broadcast_to(pos, (n, 3)), np.broadcast_to(r, (n, 3, 3)))

    def com_of(p_t: np.ndarray, sel=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        sub = {s: (soles[s][0][sel], soles[s][1][sel]) for s in LEGS}
        joints = _whole_body(p_t, rot[sel], sub, g)
        return com_batch(kin, p_t, rot[sel], joints), joints

    # Newton on the first sample (a guess of 3.5 cm torso-above-CoM, a typical crouch), then
    # start every sample from that torso-to-CoM offset in torso axes and use its sensitivity.
    first = slice(0, 1)
    p0 = target[:1] + rot[0] @ np.array([0.0, 0.0, 0.035])
    for _ in range(max_iter):
        c0, j0 = com_of(p0, first)
        err0 = target[0] - c0[0]
        sens = com_sensitivity(kin, p0[0], rot[0], j0[0])
        if np.max(np.abs(err0)) < tol:
            break
        p0 = p0 + np.linalg.solve(sens, err0)
    inv = np.linalg.inv(sens)
    offset = rot[0].T @ (p0[0] - target[0])
    p_t = target + rot @ offset
    joints = np.empty((n, 12))
    active = np.arange(n)  # samples not yet converged: only these are re-solved
    for _ in range(max_iter):
        com, joints[active] = com_of(p_t[active], active)
        err = target[active] - com
        todo = np.max(np.abs(err), axis=1) >= tol
        active, err = active[todo], err[todo]
        p_t[active] += err @ inv.T
        if active.size == 0:
            return p_t, joints
    worst = np.max(np.abs(err))
    raise RuntimeError(f"torso_pose_for_com did not converge (error {worst:.2e} m)")


@dataclass(frozen=True)
class BodyRates:
    """Torso-origin velocity and acceleration (world axes) and joint rates, per sample."""

    torso_vel: np.ndarray  # (N, 3)
    torso_acc: np.ndarray  # (N, 3)
    joint_vel: np.ndarray  # (N, 12) JOINT_NAMES order
    joint_acc: np.ndarray  # (N, 12)


def whole_body_rates(
    kin: RobotKinematics,
    torso_pos: np.ndarray,
    torso_rot: np.ndarray,
    joints: np.ndarray,
    torso_omega: np.ndarray,
    torso_omega_dot: np.ndarray,
    sole_vel: dict[str, np.ndarray],
    sole_acc: dict[str, np.ndarray],
    com_vel: np.ndarray,
    com_acc: np.ndarray,
) -> BodyRates:
    """Exact first and second derivatives of a whole-body IK solution that tracks a CoM target.

    Unknowns per sample: the free-flyer velocity v (torso twist in body axes, 12 joint rates).
    Constraints: both sole twists (12 rows, sole frame Jacobians, world axes), the CoM velocity
    (3, CoM Jacobian) and the torso angular velocity (3) — an 18×18 system, regular away from a
    straight knee. Accelerations solve the same system with the velocity-product terms (J̇ v,
    from pinocchio with zero acceleration) moved to the right-hand side. Sole arrays are
    (N, 6) [linear; angular], world axes; torso ω and ω̇ are world axes.
    """
    model, data = kin.model, kin.data
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    fids = [kin.sole_frame_ids[s] for s in LEGS]
    vidx = kin.joint_v_idx
    q_all = configurations(kin, torso_pos, torso_rot, joints)
    n, nv = q_all.shape[0], model.nv
    rot = np.broadcast_to(torso_rot, (n, 3, 3))
    w_body = np.einsum("nji,nj->ni", rot, np.broadcast_to(torso_omega, (n, 3)))
    wd_body = np.einsum("nji,nj->ni", rot, np.broadcast_to(torso_omega_dot, (n, 3)))
    rhs_v = np.concatenate([sole_vel["L"], sole_vel["R"], com_vel, w_body], axis=1)
    rhs_a = np.concatenate([sole_acc["L"], sole_acc["R"], com_acc, wd_body], axis=1)
    mats = np.zeros((n, nv, nv))
    mats[:, 15:18, 3:6] = np.eye(3)
    for i, q in enumerate(q_all):
        mats[i, 12:15] = pin.jacobianCenterOfMass(model, data, q, False)
        pin.computeJointJacobians(model, data, q)
        for row, fid in zip((0, 6), fids, strict=True):
            mats[i, row : row + 6] = pin.getFrameJacobian(model, data, fid, lwa)
    v_all = np.linalg.solve(mats, rhs_v[..., None])[..., 0]
    zero, drift = np.zeros(nv), np.zeros((n, nv))
    for i, (q, v) in enumerate(zip(q_all, v_all, strict=True)):
        pin.forwardKinematics(model, data, q, v, zero)
        pin.centerOfMass(model, data, q, v, zero, False)
        for row, fid in zip((0, 6), fids, strict=True):
            drift[i, row : row + 6] = pin.getFrameClassicalAcceleration(
                model, data, fid, lwa
            ).vector
        drift[i, 12:15] = data.acom[0]
    a_all = np.linalg.solve(mats, (rhs_a - drift)[..., None])[..., 0]
    lin_v, lin_a, ang_v = v_all[:, :3], a_all[:, :3], v_all[:, 3:6]
    torso_vel = np.einsum("nij,nj->ni", rot, lin_v)
    torso_acc = np.einsum("nij,nj->ni", rot, lin_a + np.cross(ang_v, lin_v))
    return BodyRates(torso_vel, torso_acc, v_all[:, vidx], a_all[:, vidx])
