"""Leg IK: exact FK round trips, clear failures, the CoM-placing torso and exact rates."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from gss.motions.leg_ik import (
    IKError,
    LegGeometry,
    configurations,
    default_geometry,
    leg_ik,
    solve_leg,
    torso_pose_for_com,
    whole_body_ik,
    whole_body_rates,
)
from robot_io.frames import euler_rates_to_angular_acceleration, euler_rates_to_angular_velocity
from robot_io.kinematics import standing_posture


@pytest.fixture(scope="module")
def geom():
    return default_geometry()


def _random_pose(rng: np.random.Generator) -> pin.SE3:
    return pin.SE3(Rotation.random(random_state=rng).as_matrix(), rng.normal(0, 0.5, 3))


def _random_joints(rng: np.random.Generator, geom: LegGeometry, n: int) -> np.ndarray:
    """Joint vectors inside the limits, the knee kept off its straight singularity."""
    margin = 1e-3
    j = rng.uniform(geom.lower + margin, geom.upper - margin, (n, 12))
    j[:, [3, 9]] = np.maximum(j[:, [3, 9]], 0.05)
    return j


def test_geometry_read_from_the_model(geom):
    assert geom.thigh == pytest.approx(0.220) and geom.calf == pytest.approx(0.189)
    np.testing.assert_allclose(geom.hip_offset["L"], [0, 0.0625, 0])
    np.testing.assert_allclose(geom.sole_offset["R"], [0.030, 0, -0.104])


def test_single_pose_round_trip(kin, geom):
    """FK of random joints, then IK of the resulting sole poses, gives the joints back."""
    rng = np.random.default_rng(0)
    for joints in _random_joints(rng, geom, 200):
        torso = _random_pose(rng)
        q = kin.configuration(torso.translation, pin.Quaternion(torso.rotation).coeffs(), joints)
        soles = kin.sole_poses(q)
        solved = whole_body_ik(torso, soles["L"], soles["R"])
        np.testing.assert_allclose(solved, joints, atol=1e-9)
        again = kin.sole_poses(kin.configuration(torso.translation, q[3:7], solved))
        for s in "LR":
            np.testing.assert_allclose(again[s].translation, soles[s].translation, atol=1e-9)
            np.testing.assert_allclose(again[s].rotation, soles[s].rotation, atol=1e-9)


def test_batched_round_trip(kin, geom):
    rng = np.random.default_rng(1)
    n = 300
    joints = _random_joints(rng, geom, n)
    rot = Rotation.random(n, random_state=rng).as_matrix()
    pos = rng.normal(0, 0.5, (n, 3))
    q = configurations(kin, pos, rot, joints)
    soles = [kin.sole_poses(qi) for qi in q]
    for side, sl in (("L", slice(0, 6)), ("R", slice(6, 12))):
        sp = np.array([s[side].translation for s in soles])
        sr = np.array([s[side].rotation for s in soles])
        sol = solve_leg(side, pos, rot, sp, sr)
        assert sol.ok and sol.angles.shape == (n, 6)
        np.testing.assert_allclose(sol.angles, joints[:, sl], atol=1e-9)


def test_out_of_reach_is_reported(geom):
    torso = pin.SE3.Identity()
    far = pin.SE3(np.eye(3), np.array([0.0, 0.0625, -0.6]))  # leg is 0.513 m straight
    sol = solve_leg("L", torso.translation, torso.rotation, far.translation, far.rotation)
    assert not sol.reachable and not sol.ok
    with pytest.raises(IKError, match="out of reach"):
        leg_ik("L", torso, far)


def test_joint_limit_violation_is_reported():
    """A reachable sole that needs 80° of hip yaw: the error names the joint and its limits."""
    torso = pin.SE3.Identity()
    yawed = pin.SE3(pin.utils.rotate("z", np.radians(80)), np.array([0.03, 0.0625, -0.45]))
    with pytest.raises(IKError, match="L_hip_yaw"):
        whole_body_ik(torso, yawed, pin.SE3(np.eye(3), np.array([0.03, -0.0625, -0.45])))


def test_batched_error_names_the_sample():
    rot = np.tile(np.eye(3), (3, 1, 1))
    sole = np.array([[0.03, 0.0625, -0.45], [0.03, 0.0625, -0.45], [0.03, 0.0625, -0.7]])
    with pytest.raises(IKError, match="sample 2"):
        leg_ik("L", (np.zeros((3, 3)), rot), (sole, rot))


def test_torso_pose_for_com_puts_the_com_on_target(kin):
    rng = np.random.default_rng(2)
    n = 50
    left = np.array([0.0, 0.07, 0.0]) + rng.normal(0, 0.01, (n, 3)) * [1, 1, 0]
    right = np.array([0.0, -0.07, 0.0]) + rng.normal(0, 0.01, (n, 3)) * [1, 1, 0]
    right[:, 2] += np.linspace(0, 0.04, n)  # one foot lifting
    yaw = rng.uniform(-0.1, 0.1, n)
    rot = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    target = np.column_stack([rng.uniform(-0.02, 0.02, n), rng.uniform(-0.05, 0.05, n)])
    target = np.column_stack([target, np.full(n, 0.40)])
    torso, joints = torso_pose_for_com(target, rot, (left, rot), (right, rot), kin=kin)
    q = configurations(kin, torso, rot, joints)
    for i in range(n):
        np.testing.assert_allclose(kin.com(q[i]), target[i], atol=1e-9)
        soles = kin.sole_poses(q[i])
        np.testing.assert_allclose(soles["L"].translation, left[i], atol=1e-9)
        np.testing.assert_allclose(soles["R"].translation, right[i], atol=1e-9)


def test_whole_body_rates_match_finite_differences(kin):
    """A known joint/torso trajectory: the rates solved from task rates give it back."""
    rng = np.random.default_rng(3)
    th0 = standing_posture(kin) + rng.normal(0, 0.05, 12)
    thd, thdd = rng.normal(0, 0.5, 12), rng.normal(0, 2, 12)
    p0, pd, pdd = rng.normal(0, 0.1, 3), rng.normal(0, 0.3, 3), rng.normal(0, 1, 3)
    e0, ed, edd = rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3), rng.normal(0, 2, 3)

    def rot(e):
        return Rotation.from_euler("ZYX", e[::-1]).as_matrix()

    def state(t):
        q = configurations(
            kin,
            p0 + pd * t + pdd * t * t / 2,
            rot(e0 + ed * t + edd * t * t / 2),
            th0 + thd * t + thdd * t * t / 2,
        )[0]
        return kin.sole_poses(q), kin.com(q)

    h = 1e-4
    (s_m, c_m), (s_0, c_0), (s_p, c_p) = (state(t) for t in (-h, 0.0, h))
    vel, acc = {}, {}
    for side in "LR":
        x = [s[side].translation for s in (s_m, s_0, s_p)]
        r = [s[side].rotation for s in (s_m, s_0, s_p)]
        w = pin.log3(r[2] @ r[0].T) / (2 * h)
        wd = (pin.log3(r[2] @ r[1].T) - pin.log3(r[1] @ r[0].T)) / h**2
        vel[side] = np.concatenate([(x[2] - x[0]) / (2 * h), w])[None]
        acc[side] = np.concatenate([(x[2] - 2 * x[1] + x[0]) / h**2, wd])[None]
    rates = whole_body_rates(
        kin,
        p0[None],
        rot(e0)[None],
        th0[None],
        euler_rates_to_angular_velocity(e0, ed)[None],
        euler_rates_to_angular_acceleration(e0, ed, edd)[None],
        vel,
        acc,
        ((c_p - c_m) / (2 * h))[None],
        ((c_p - 2 * c_0 + c_m) / h**2)[None],
    )
    np.testing.assert_allclose(rates.joint_vel[0], thd, atol=1e-6)
    np.testing.assert_allclose(rates.torso_vel[0], pd, atol=1e-6)
    np.testing.assert_allclose(rates.joint_acc[0], thdd, atol=1e-4)
    np.testing.assert_allclose(rates.torso_acc[0], pdd, atol=1e-4)
