"""B rows of the flat-foot task model against finite differences through pinocchio (Eq. 12)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from gss.control.actions import COM, FORCE, MOMENT, SWING, TORSO, ZMP
from gss.control.task_model import PlatformKinematics, TaskModel
from robot_io.kinematics import standing_posture

H = 1e-6


def _placed(kin, model_, joints, ref_sole, ref="L"):
    """Configuration with the reference sole at ref_sole (independent of TaskModel)."""
    q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints)
    data = kin.model.createData()
    pin.framesForwardKinematics(kin.model, data, q)
    base = ref_sole * data.oMf[model_.sole_fid[ref]].inverse()
    q[:3] = base.translation
    q[3:7] = pin.Quaternion(base.rotation).coeffs()
    pin.framesForwardKinematics(kin.model, data, q)
    return q, data, base


def _random_joints(kin, rng):
    return standing_posture(kin) + rng.uniform(-0.15, 0.15, 12)


def _base_velocity_fd(kin, tm, joints, k, ref_sole, ref="L"):
    """Base twist (pinocchio's body-frame v[:6]) for θ̇ = e_k, from the placement's change."""
    _, _, b0 = _placed(kin, tm, joints, ref_sole, ref)
    jp = joints.copy()
    jp[k] += H
    _, _, b1 = _placed(kin, tm, jp, ref_sole, ref)
    return pin.log6(b0.inverse() * b1).vector / H


@pytest.mark.parametrize("stance", [("L", "R"), ("L",)])
def test_kinematic_rows_match_finite_differences(kin, stance):
    tm = TaskModel(kin)
    rng = np.random.default_rng(0)
    ref_sole = pin.SE3(np.eye(3), np.array([0.03, 0.0625, 0.0]))
    for _ in range(5):
        joints = _random_joints(kin, rng)
        st = tm.update(joints, np.zeros(12), stance, ref_sole, PlatformKinematics.at_rest(9.81))
        for k in range(12):
            jp = joints.copy()
            jp[k] += H
            sp = tm.update(jp, np.zeros(12), stance, ref_sole, PlatformKinematics.at_rest(9.81))
            fd_torso = np.concatenate(
                [(sp.torso_pos - st.torso_pos) / H, pin.log3(sp.torso_rot @ st.torso_rot.T) / H]
            )
            fd_swing_rot = pin.log3(sp.swing_rot @ st.swing_rot.T) / H
            if len(stance) == 1:  # torso axes: rotation of the relative pose seen from the torso
                fd_swing_rot = pin.log3(st.swing_rot.T @ sp.swing_rot) / H
                fd_swing_rot = st.swing_rot @ fd_swing_rot
            else:
                fd_swing_rot = st.swing_rot @ pin.log3(st.swing_rot.T @ sp.swing_rot) / H
            fd_swing = np.concatenate([(sp.swing_pos - st.swing_pos) / H, fd_swing_rot])
            fd_com = (sp.com - st.com) / H
            for rows, fd in (
                (TORSO, fd_torso),
                (SWING, fd_swing),
                (COM, fd_com),
                (FORCE, kin.total_mass * fd_com),
            ):
                b = st.B[rows, k]
                scale = max(np.linalg.norm(b), 1e-3)
                assert np.linalg.norm(b - fd) / scale < 1e-5, (rows, k, b, fd)


@pytest.mark.parametrize("stance", [("L", "R"), ("R",)])
def test_constrained_rows_are_each_jacobians_own_product(kin, stance):
    """B's torso, CoM, angular-momentum (and second-sole) rows, made in one stacked product,
    are bit for bit J_b N + J_θ of each Jacobian on its own."""
    tm = TaskModel(kin)
    rng = np.random.default_rng(8)
    ref, other = stance[0], "R" if stance[0] == "L" else "L"
    ref_sole = pin.SE3(np.eye(3), np.array([0.03, 0.0625, 0.0]))
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for _ in range(5):
        joints = _random_joints(kin, rng)
        st = tm.update(joints, np.zeros(12), stance, ref_sole, PlatformKinematics.at_rest(9.81))
        q, _, _ = _placed(kin, tm, joints, ref_sole, ref)
        m, d = kin.model, kin.model.createData()
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        j_ref = pin.getFrameJacobian(m, d, tm.sole_fid[ref], lwa)
        n_map = -np.linalg.inv(j_ref[:, :6]) @ j_ref[:, 6:]
        own = [
            (TORSO, pin.getFrameJacobian(m, d, tm.torso_fid, lwa)),
            (COM, pin.jacobianCenterOfMass(m, d, q, False)),
            (MOMENT, pin.computeCentroidalMap(m, d, q)[3:]),
        ]
        for rows, j in own:
            assert st.B[rows].tobytes() == (j[:, :6] @ n_map + j[:, 6:]).tobytes(), rows
        if len(stance) == 2:
            j = pin.getFrameJacobian(m, d, tm.sole_fid[other], lwa)
            rel = j[:, :6] @ n_map + j[:, 6:]
            r = ref_sole.rotation.T
            assert st.B[SWING].tobytes() == np.concatenate([r @ rel[:3], r @ rel[3:]]).tobytes()


def test_angular_momentum_rows_match_pinocchio(kin):
    """M rows: angular momentum about the CoM per joint velocity, base motion from the placement."""
    tm = TaskModel(kin)
    rng = np.random.default_rng(1)
    ref_sole = pin.SE3(np.eye(3), np.array([0.03, 0.0625, 0.0]))
    for _ in range(3):
        joints = _random_joints(kin, rng)
        st = tm.update(joints, np.zeros(12), ("L", "R"), ref_sole, PlatformKinematics.at_rest(9.81))
        q, _, _ = _placed(kin, tm, joints, ref_sole)
        data = kin.model.createData()
        for k in range(12):
            v = np.zeros(kin.model.nv)
            v[:6] = _base_velocity_fd(kin, tm, joints, k, ref_sole)
            v[kin.joint_v_idx[k]] = 1.0
            h = pin.computeCentroidalMomentum(kin.model, data, q, v)
            b = st.B[MOMENT, k]
            assert np.linalg.norm(b - h.angular) / max(np.linalg.norm(b), 1e-3) < 1e-4


def test_zmp_rows_match_numeric_linearisation(kin):
    """ZMP from the contact wrench pinocchio's RNEA needs for θ̈ = ε e_k (at rest, flat)."""
    tm = TaskModel(kin)
    rng = np.random.default_rng(2)
    ref_sole = pin.SE3(np.eye(3), np.array([0.03, 0.0625, 0.0]))
    data = kin.model.createData()
    for _ in range(3):
        joints = _random_joints(kin, rng)
        st = tm.update(joints, np.zeros(12), ("L", "R"), ref_sole, PlatformKinematics.at_rest(9.81))
        q, _, base = _placed(kin, tm, joints, ref_sole)

        def zmp(a: np.ndarray, q=q, base=base) -> np.ndarray:
            tau = pin.rnea(kin.model, data, q, np.zeros(kin.model.nv), a)
            wrench = pin.Force(tau[:6])  # total external wrench needed, base frame
            w = base.act(wrench)  # world frame, about the world origin
            f, m = w.linear, w.angular
            return np.array([-m[1] / f[2], m[0] / f[2]])  # ZMP on z = 0

        z0 = zmp(np.zeros(kin.model.nv))
        np.testing.assert_allclose(z0, st.offset[ZMP], atol=1e-9)
        eps = 1e-4
        for k in range(12):
            a = np.zeros(kin.model.nv)
            a[:6] = _base_velocity_fd(kin, tm, joints, k, ref_sole) * eps
            a[kin.joint_v_idx[k]] = eps
            fd = (zmp(a) - z0) / eps
            b = st.B[ZMP, k]
            assert np.linalg.norm(b - fd) / max(np.linalg.norm(b), 1e-3) < 1e-3, (k, b, fd)


def test_point_acceleration_is_the_rigid_body_formula():
    """a_O + α × r + ω × (ω × r) + 2 ω × v: the scalar form is the vector formula."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        a_o, alpha, omega, v_o = rng.normal(size=(4, 3)) * rng.choice([1e-3, 1.0, 10.0], (4, 1))
        pk = PlatformKinematics(np.eye(3), omega, alpha, v_o, a_o, np.array([0.0, 0.0, -9.81]))
        r, v = rng.normal(size=(2, 3))
        vector = (
            a_o
            + np.cross(alpha, r)
            + np.cross(omega, np.cross(omega, r))
            + 2.0 * np.cross(omega, v)
        )
        np.testing.assert_allclose(pk.point_acceleration(r, v), vector, rtol=0, atol=1e-12)
    # a point at rest on a platform turning at constant rate: the centripetal term alone
    pk = PlatformKinematics.at_rest(9.81)
    pk.omega = np.array([0.0, 0.0, 2.0])
    np.testing.assert_allclose(
        pk.point_acceleration(np.array([0.5, 0.0, 0.0]), np.zeros(3)), [-2.0, 0.0, 0.0]
    )


def _along(tm, joints, joint_vel, stance, ref_sole, t):
    """Task state at θ + θ̇ t (θ̈ = 0): a point of the path whose accelerations are the drifts."""
    return tm.update(
        joints + joint_vel * t, joint_vel, stance, ref_sole, PlatformKinematics.at_rest(9.81)
    )


def _angular_rate(rot, t: float, d: float) -> np.ndarray:
    """ω with Ṙ Rᵀ = [ω]×, central difference of rot(t) (in the axes rot is expressed in)."""
    return pin.log3(rot(t + d) @ rot(t - d).T) / (2 * d)


@pytest.mark.parametrize("stance", [("L", "R"), ("R",)])
def test_kinematic_offsets_are_the_rows_drift(kin, stance):
    """The torso and CoM rows' offsets, and the second sole's in double stance, are each row's
    acceleration at θ̈ = 0 (J̇θ̇, the reference sole held still), against second differences
    along θ + θ̇t. The single-stance swing rows keep none, on purpose: with their drift the
    foot lands on time and the gait falls (docs/design.md#swing-drift)."""
    tm = TaskModel(kin)
    rng = np.random.default_rng(11)
    ref_sole = pin.SE3(np.eye(3), np.array([0.03, -0.0625, 0.0]))
    h, d = 1e-3, 1e-5
    rows_checked = [(TORSO, "torso")] + ([(SWING, "swing")] if len(stance) == 2 else [])
    for _ in range(4):
        joints = _random_joints(kin, rng)
        joint_vel = rng.uniform(-1.5, 1.5, 12)

        def at(t, joints=joints, joint_vel=joint_vel):
            return _along(tm, joints, joint_vel, stance, ref_sole, t)

        st, sp, sm = at(0.0), at(h), at(-h)
        for rows, name in rows_checked:
            pos = lambda s, name=name: getattr(s, f"{name}_pos")  # noqa: E731
            rot = lambda t, name=name: getattr(at(t), f"{name}_rot")  # noqa: E731
            lin = (pos(sp) - 2 * pos(st) + pos(sm)) / h**2
            ang = (_angular_rate(rot, h, d) - _angular_rate(rot, -h, d)) / (2 * h)
            fd = np.concatenate([lin, ang])
            got = st.offset[rows]
            assert np.linalg.norm(got - fd) < 1e-3 * max(np.linalg.norm(fd), 1.0), (rows, got, fd)
        fd_com = (sp.com - 2 * st.com + sm.com) / h**2
        tol = 1e-3 * max(np.linalg.norm(fd_com), 1.0)
        np.testing.assert_allclose(st.offset[COM], fd_com, atol=tol)
        np.testing.assert_allclose(st.offset[FORCE], kin.total_mass * st.offset[COM])
        if len(stance) == 1:
            assert not st.offset[SWING].any()
