"""robot_io.frames: every conversion against scipy, round trips, and rates by finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot_io.frames import (
    AXIS_NAMES,
    angular_acceleration_to_euler_accelerations,
    angular_velocity_to_euler_rates,
    axis_quat,
    cross3,
    euler321_from_matrix,
    euler321_from_matrix_scalar,
    euler321_matrix,
    euler321_matrix_scalar,
    euler321_matrix_scipy,
    euler321_motion_one,
    euler321_quaternion,
    euler321_quaternion_composed,
    euler_rate_matrix,
    euler_rates_to_angular_acceleration,
    euler_rates_to_angular_velocity,
    euler_rates_to_omega_alpha_scalar,
    qconj,
    qmul,
    qrot,
    roll_pitch_from_matrix,
    skew,
    yaw_matrix,
)


def _angles(n: int, seed: int = 0) -> np.ndarray:
    """Random 3-2-1 angles away from gimbal lock (|pitch| < 80°)."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi], (n, 3))


def _scipy(angles: np.ndarray) -> Rotation:
    return Rotation.from_euler("ZYX", angles[..., ::-1])  # R = Rz(θ3) Ry(θ2) Rx(θ1)


def _matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions, column by column through qrot."""
    return np.stack([qrot(q, e) for e in np.eye(3)], axis=-1)


def test_pose_axes():
    assert AXIS_NAMES == ("x", "y", "z", "roll", "pitch", "yaw")


# -- rotation matrices ------------------------------------------------------------------------


def test_matrices_match_scipy_and_each_other():
    a = _angles(200)
    ref = _scipy(a).as_matrix()
    np.testing.assert_allclose(euler321_matrix(a), ref, atol=1e-15)
    np.testing.assert_array_equal(euler321_matrix_scipy(a), ref)
    one = np.array([euler321_matrix_scalar(x) for x in a])
    np.testing.assert_allclose(one, ref, atol=1e-15)
    # one sample and leading axes give the same as the flat batch
    np.testing.assert_array_equal(euler321_matrix(a[7]), euler321_matrix(a)[7])
    grid = euler321_matrix(a.reshape(10, 20, 3))
    np.testing.assert_array_equal(grid.reshape(200, 3, 3), euler321_matrix(a))


def test_matrix_is_rz_ry_rx():
    roll, pitch, yaw = 0.3, -0.2, 1.1
    rx = Rotation.from_rotvec([roll, 0, 0]).as_matrix()
    ry = Rotation.from_rotvec([0, pitch, 0]).as_matrix()
    rz = Rotation.from_rotvec([0, 0, yaw]).as_matrix()
    np.testing.assert_allclose(euler321_matrix([roll, pitch, yaw]), rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(yaw_matrix(yaw), rz, atol=1e-15)


# -- Euler angles of rotation matrices --------------------------------------------------------


def test_euler_round_trips():
    a = _angles(200, seed=1)
    r = euler321_matrix(a)
    np.testing.assert_allclose(euler321_from_matrix(r), a, atol=1e-12)
    np.testing.assert_allclose([euler321_from_matrix_scalar(m) for m in r], a, atol=1e-12)
    np.testing.assert_allclose([roll_pitch_from_matrix(m) for m in r], a[:, :2], atol=1e-12)


# -- quaternions ------------------------------------------------------------------------------


def test_quaternions_match_scipy():
    a = _angles(200, seed=2)
    ref = _scipy(a).as_quat()
    np.testing.assert_allclose(euler321_quaternion(a), ref, atol=1e-15)
    # the composed form is the same rotation (q and -q alike): compare the matrices
    np.testing.assert_allclose(
        _matrices(euler321_quaternion_composed(a)), euler321_matrix(a), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.norm(euler321_quaternion_composed(a), axis=-1), 1.0)


@pytest.mark.parametrize("shape", [(3,), (1, 3), (5, 3), (16, 3)])
def test_the_few_sample_quaternions_are_scipys_bit_for_bit(shape):
    # the plant drives the platform with them: a last-bit difference would change every episode
    rng = np.random.default_rng(7)
    for scale in (1e-9, 0.3, np.pi):
        a = rng.uniform(-scale, scale, shape)
        a.flat[0] = 0.0
        ref = Rotation.from_euler("ZYX", a[..., ::-1]).as_quat()
        got = euler321_quaternion(a)
        assert got.shape == ref.shape and np.array_equal(got, ref)
    many = rng.uniform(-np.pi, np.pi, (4000, 3))
    batch = np.concatenate([euler321_quaternion(many[i : i + 5]) for i in range(0, 4000, 5)])
    assert np.array_equal(batch, Rotation.from_euler("ZYX", many[:, ::-1]).as_quat())


def test_quaternion_algebra():
    rng = np.random.default_rng(3)
    p, q = Rotation.random(50, random_state=rng), Rotation.random(50, random_state=rng)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(
        _matrices(qmul(p.as_quat(), q.as_quat())), (p * q).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(qrot(q.as_quat(), v), q.apply(v), atol=1e-12)
    np.testing.assert_allclose(qrot(qconj(q.as_quat()), q.apply(v)), v, atol=1e-12)
    angle = rng.uniform(-np.pi, np.pi, 50)
    axis = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(
        axis_quat(axis, angle), Rotation.from_rotvec(angle[:, None] * axis).as_quat(), atol=1e-15
    )


# -- Euler-angle rates and angular velocity ---------------------------------------------------


def _euler_path(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Large smooth 3-2-1 angle paths (away from gimbal lock) with exact rates."""
    amp = np.array([0.9, 0.7, 2.0])
    w = np.array([1.3, 0.7, 0.5])
    ph = np.array([0.2, 1.1, -0.4])
    arg = w * t[:, None] + ph
    return amp * np.sin(arg), amp * w * np.cos(arg), -amp * w**2 * np.sin(arg)


def test_angular_velocity_and_acceleration_match_finite_differences():
    h = 1e-5
    t = np.linspace(0, 10, 201)
    q, qd, qdd = _euler_path(t)
    omega = euler_rates_to_angular_velocity(q, qd)
    # world-frame ω: R(t+h) R(t-h)^T = exp([2h ω]) + O(h^3)
    fd = (_scipy(_euler_path(t + h)[0]) * _scipy(_euler_path(t - h)[0]).inv()).as_rotvec()
    np.testing.assert_allclose(omega, fd / (2 * h), atol=1e-8)
    alpha = euler_rates_to_angular_acceleration(q, qd, qdd)
    qp, qdp, _ = _euler_path(t + h)
    qm, qdm, _ = _euler_path(t - h)
    fd_alpha = euler_rates_to_angular_velocity(qp, qdp) - euler_rates_to_angular_velocity(qm, qdm)
    np.testing.assert_allclose(alpha, fd_alpha / (2 * h), atol=1e-7)


def test_scalar_rates_match_the_vectorised_ones():
    q, qd, qdd = _euler_path(np.linspace(0, 10, 51))
    for a, d, dd in zip(q, qd, qdd, strict=True):
        omega, alpha = euler_rates_to_omega_alpha_scalar(a, d, dd)
        np.testing.assert_array_equal(omega, euler_rates_to_angular_velocity(a, d))
        np.testing.assert_allclose(
            alpha, euler_rates_to_angular_acceleration(a, d, dd), rtol=0, atol=1e-14
        )


def test_one_samples_motion_is_the_vectorised_functions_bit_for_bit():
    q, qd, qdd = _euler_path(np.linspace(0, 10, 201))
    rng = np.random.default_rng(7)
    wild = rng.normal(size=(200, 3, 3)) * np.array([3.0, 10.0, 100.0])[None, :, None]
    wild[::7, 0, 1] = 0.0  # exact zeros (a level platform) and negative zeros
    wild[::5, 1] = -0.0
    samples = [*zip(q, qd, qdd, strict=True), *wild]
    for a, d, dd in samples:
        rot, omega, alpha = euler321_motion_one(a, d, dd)
        assert rot.tobytes() == euler321_matrix(a).tobytes()
        assert omega.tobytes() == euler_rates_to_angular_velocity(a, d).tobytes()
        assert alpha.tobytes() == euler_rates_to_angular_acceleration(a, d, dd).tobytes()


def test_rates_from_angular_velocity_invert_the_forward_map():
    q, qd, qdd = _euler_path(np.linspace(0, 10, 101))
    e = euler_rate_matrix(q)
    omega = euler_rates_to_angular_velocity(q, qd)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", e, qd), omega, atol=1e-14)
    np.testing.assert_allclose(angular_velocity_to_euler_rates(q, omega), qd, atol=1e-12)
    omega_dot = euler_rates_to_angular_acceleration(q, qd, qdd)
    back = angular_acceleration_to_euler_accelerations(q, qd, omega_dot)
    np.testing.assert_allclose(back, qdd, atol=1e-11)


# -- cross products ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_skew_and_cross3_are_the_cross_product(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_array_equal(cross3(a, b), np.cross(a, b))
    # Python floats for float64 arrays, the same numbers for tuples and other dtypes
    assert cross3(a, b).tobytes() == cross3(tuple(a.tolist()), b).tobytes()
    np.testing.assert_array_equal(
        cross3(a.astype(np.float32), b), np.cross(a.astype(np.float32), b)
    )
    np.testing.assert_array_equal(cross3(np.array([1, 2, 3]), np.array([4, 5, 6])), [-3, 6, -3])
    np.testing.assert_allclose(skew(a) @ b, cross3(a, b), atol=1e-15)
    np.testing.assert_array_equal(skew(a), -skew(a).T)
