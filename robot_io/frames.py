"""Frames and rotations: 3-2-1 Euler angles, rotation matrices, quaternions, angular rates.

Every pose in the code base is [x, y, z, θ1, θ2, θ3] with R = Rz(θ3) Ry(θ2) Rx(θ1) (roll about
x, pitch about y, yaw about z); its "rates" are the time derivatives of that 6-vector (Euler-angle
rates), not twists. docs/frames.md describes the frames (world, platform, sole, torso).

Some conversions come in more than one implementation. They agree to the last bit or two, but
not exactly, and the recorded results depend on which one each caller uses, so each caller keeps
its own:

- vectorised closed forms (`euler321_matrix`, the rate conversions): numpy, any leading axes;
  on one sample a quarter of scipy's per-call cost, so they also serve the per-tick paths;
- scipy-backed forms (`euler321_matrix_scipy`, `euler321_from_matrix`, `euler321_quaternion`):
  the reference motions and the pybullet platform;
- `*_scalar` forms: one sample in pinocchio's C++ or in Python floats, for the estimator's tick
  (5-20× cheaper than the vectorised forms on one sample);
- `euler321_quaternion_composed`: the viewer's product of axis quaternions.

Quaternions are (x, y, z, w), the order of pybullet, scipy, pinocchio's coeffs() and rerun.
"""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
from scipy.spatial.transform import Rotation

AXIS_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")  # pose coordinates

# -- rotation matrices ------------------------------------------------------------------------


_pin: ModuleType | None = None


def _pinocchio() -> ModuleType:
    """pinocchio, imported at the first scalar call: the vectorised helpers, all that the platform
    and the recorder need, do not load it."""
    global _pin
    if _pin is None:
        import pinocchio

        _pin = pinocchio
    return _pin


def euler321_matrix(angles: np.ndarray) -> np.ndarray:
    """R = Rz(θ3) Ry(θ2) Rx(θ1) of 3-2-1 Euler angles [θ1, θ2, θ3], (..., 3) -> (..., 3, 3)."""
    a = np.asarray(angles, dtype=float)
    c1, c2, c3 = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    s1, s2, s3 = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    rows = [
        [c3 * c2, c3 * s2 * s1 - s3 * c1, c3 * s2 * c1 + s3 * s1],
        [s3 * c2, s3 * s2 * s1 + c3 * c1, s3 * s2 * c1 - c3 * s1],
        [-s2, c2 * s1, c2 * c1],
    ]
    m = np.array(rows)  # (3, 3, ...): one array call, cheaper than nested np.stack
    return m if m.ndim == 2 else np.moveaxis(m, (0, 1), (-2, -1))


def euler321_matrix_scipy(angles: np.ndarray) -> np.ndarray:
    """`euler321_matrix` through scipy's quaternions, (..., 3) -> (..., 3, 3) (reference motion)."""
    return Rotation.from_euler("ZYX", np.asarray(angles)[..., ::-1]).as_matrix()


def euler321_matrix_scalar(angles: np.ndarray) -> np.ndarray:
    """`euler321_matrix` of one (3,) sample by pinocchio (the estimator's tick)."""
    return _pinocchio().rpy.rpyToMatrix(np.asarray(angles, float))


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rz(yaw) of one angle, (3, 3)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# -- Euler angles of rotation matrices ----------------------------------------------------------


def euler321_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """3-2-1 Euler angles [θ1, θ2, θ3] of rotation matrices, (..., 3, 3) -> (..., 3) (scipy)."""
    return Rotation.from_matrix(rotation).as_euler("ZYX")[..., ::-1]


def euler321_from_matrix_scalar(rotation: np.ndarray) -> np.ndarray:
    """`euler321_from_matrix` of one (3, 3) matrix by pinocchio (the estimator's tick)."""
    return _pinocchio().rpy.matrixToRpy(rotation)


def roll_pitch_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """[θ1 roll, θ2 pitch] of one (3, 3) matrix, closed form (the plant's flip angles)."""
    pitch = np.arcsin(min(max(-float(rotation[2, 0]), -1.0), 1.0))
    roll = np.arctan2(rotation[2, 1], rotation[2, 2])
    return np.array([roll, pitch])


# -- quaternions (x, y, z, w), vectorised over leading axes -----------------------------------


_FEW_ROWS = 16  # up to this many samples, euler321_quaternion works in Python floats


def euler321_quaternion(angles: np.ndarray) -> np.ndarray:
    """Quaternion(s) of 3-2-1 Euler angles, (..., 3) -> (..., 4) (scipy's; the pybullet platform).

    Up to `_FEW_ROWS` samples (the plant's five substeps a tick) the same products as scipy's
    composition qz ⊗ qy ⊗ qx, zeros included, in Python floats: bit for bit scipy's answer
    (tested) at a quarter of its per-call cost.
    """
    angles = np.asarray(angles, dtype=float)
    if angles.ndim <= 2 and angles.size <= 3 * _FEW_ROWS:
        rows = angles.reshape(-1, 3).tolist()
        return np.array([_quaternion_321(*r) for r in rows]).reshape(*angles.shape[:-1], 4)
    return Rotation.from_euler("ZYX", angles[..., ::-1]).as_quat()


def _quaternion_321(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """scipy's compose_quat(compose_quat(qz, qy), qx) written out for one sample."""
    cz, sz = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    cy, sy = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cx, sx = math.cos(roll / 2.0), math.sin(roll / 2.0)
    # qz ⊗ qy: p = (0, 0, sz, cz), q = (0, sy, 0, cy); p_w q + q_w p + p × q, p_w q_w − p·q
    x1 = cz * 0.0 + cy * 0.0 + (0.0 * 0.0 - sz * sy)
    y1 = cz * sy + cy * 0.0 + (sz * 0.0 - 0.0 * 0.0)
    z1 = cz * 0.0 + cy * sz + (0.0 * sy - 0.0 * 0.0)
    w1 = cz * cy - 0.0 * 0.0 - 0.0 * sy - sz * 0.0
    # ⊗ qx: q = (sx, 0, 0, cx)
    return (
        w1 * sx + cx * x1 + (y1 * 0.0 - z1 * 0.0),
        w1 * 0.0 + cx * y1 + (z1 * sx - x1 * 0.0),
        w1 * 0.0 + cx * z1 + (x1 * 0.0 - y1 * sx),
        w1 * cx - x1 * sx - y1 * 0.0 - z1 * 0.0,
    )


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion product a ⊗ b (rotation b, then a), broadcasting."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate: the inverse rotation of a unit quaternion."""
    return np.asarray(q, float) * np.array([-1.0, -1.0, -1.0, 1.0])


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v by unit quaternions q (broadcasting)."""
    q = np.asarray(q, float)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def axis_quat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by `angle` (...) about a unit `axis` (3,)."""
    half = 0.5 * np.asarray(angle, float)[..., None]
    return np.concatenate([np.sin(half) * np.asarray(axis, float), np.cos(half)], axis=-1)


def euler321_quaternion_composed(angles: np.ndarray) -> np.ndarray:
    """`euler321_quaternion` as the product qz ⊗ qy ⊗ qx of axis quaternions (the viewer)."""
    a = np.asarray(angles, float)
    qx = axis_quat((1.0, 0.0, 0.0), a[..., 0])
    qy = axis_quat((0.0, 1.0, 0.0), a[..., 1])
    qz = axis_quat((0.0, 0.0, 1.0), a[..., 2])
    return qmul(qz, qmul(qy, qx))


# -- Euler-angle rates and angular velocity ---------------------------------------------------


def euler_rates_to_angular_velocity(angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """World-frame ω from 3-2-1 Euler angles and their rates, (..., 3).

    ω = θ3' e_z + θ2' Rz e_y + θ1' Rz Ry e_x (in the frame the rotation is relative to).
    """
    angles, rates = np.asarray(angles, dtype=float), np.asarray(rates, dtype=float)
    th, ps = angles[..., 1], angles[..., 2]
    d1, d2, d3 = rates[..., 0], rates[..., 1], rates[..., 2]
    cth, sth, cps, sps = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    w = np.array((d1 * cps * cth - d2 * sps, d1 * sps * cth + d2 * cps, d3 - d1 * sth))
    return w if w.ndim == 1 else np.moveaxis(w, 0, -1)  # one array call: cheap per tick


def euler_rates_to_angular_acceleration(
    angles: np.ndarray, rates: np.ndarray, accelerations: np.ndarray
) -> np.ndarray:
    """World-frame dω/dt from 3-2-1 Euler angles, their rates and accelerations, (..., 3).

    The exact time derivative of `euler_rates_to_angular_velocity`: E(q) q'' + dE/dt q'.
    """
    angles, rates = np.asarray(angles, dtype=float), np.asarray(rates, dtype=float)
    accelerations = np.asarray(accelerations, dtype=float)
    th, ps = angles[..., 1], angles[..., 2]
    d1, d2, d3 = rates[..., 0], rates[..., 1], rates[..., 2]
    cth, sth, cps, sps = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    e_qdd = euler_rates_to_angular_velocity(angles, accelerations)
    edot_qd = np.array(
        (
            -d1 * (sps * d3 * cth + cps * sth * d2) - d2 * cps * d3,
            d1 * (cps * d3 * cth - sps * sth * d2) - d2 * sps * d3,
            -d1 * cth * d2,
        )
    )
    edot_qd = edot_qd if edot_qd.ndim == 1 else np.moveaxis(edot_qd, 0, -1)
    return e_qdd + edot_qd


def euler_rates_to_omega_alpha_scalar(
    angles: np.ndarray, rates: np.ndarray, accelerations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World ω and dω/dt of one sample, in Python floats (the estimator's tick).

    The formulas of the two vectorised functions above; on one sample those cost ~20 µs each,
    this ~3 µs. dω/dt sums its terms left to right, so its last bit can differ from theirs.
    """
    th, ps = float(angles[1]), float(angles[2])
    d1, d2, d3 = float(rates[0]), float(rates[1]), float(rates[2])
    a1, a2, a3 = float(accelerations[0]), float(accelerations[1]), float(accelerations[2])
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    omega = np.array([d1 * cp * ct - d2 * sp, d1 * sp * ct + d2 * cp, d3 - d1 * st])
    alpha = np.array(
        [
            a1 * cp * ct - a2 * sp - d1 * (sp * d3 * ct + cp * st * d2) - d2 * cp * d3,
            a1 * sp * ct + a2 * cp + d1 * (cp * d3 * ct - sp * st * d2) - d2 * sp * d3,
            a3 - a1 * st - d1 * ct * d2,
        ]
    )
    return omega, alpha


def euler321_motion_one(
    angles: np.ndarray, rates: np.ndarray, accelerations: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, ω, dω/dt) of one (3,) sample: `euler321_matrix`, `euler_rates_to_angular_velocity`
    and `euler_rates_to_angular_acceleration` at once (a controller's tick).

    numpy's own sines and cosines of the three angles (one call each), then the same products
    and sums as the vectorised functions, in the same order, in Python floats: bit for bit
    theirs (tested), for a fifth of the cost of the three calls on one sample.
    """
    c1, c2, c3 = np.cos(angles).tolist()
    s1, s2, s3 = np.sin(angles).tolist()
    d1, d2, d3 = (float(v) for v in rates)
    a1, a2, a3 = (float(v) for v in accelerations)
    rot = np.array(
        [
            [c3 * c2, c3 * s2 * s1 - s3 * c1, c3 * s2 * c1 + s3 * s1],
            [s3 * c2, s3 * s2 * s1 + c3 * c1, s3 * s2 * c1 - c3 * s1],
            [-s2, c2 * s1, c2 * c1],
        ]
    )
    omega = np.array((d1 * c3 * c2 - d2 * s3, d1 * s3 * c2 + d2 * c3, d3 - d1 * s2))
    alpha = np.array(
        (
            (a1 * c3 * c2 - a2 * s3) + (-d1 * (s3 * d3 * c2 + c3 * s2 * d2) - d2 * c3 * d3),
            (a1 * s3 * c2 + a2 * c3) + (d1 * (c3 * d3 * c2 - s3 * s2 * d2) - d2 * s3 * d3),
            (a3 - a1 * s2) + (-d1 * c2 * d2),
        )
    )
    return rot, omega, alpha


def euler_rate_matrix(angles: np.ndarray) -> np.ndarray:
    """E with ω = E · (Euler rates), (..., 3) -> (..., 3, 3); columns: the rates of θ1, θ2, θ3."""
    angles = np.asarray(angles, dtype=float)
    eye = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3))
    return np.stack([euler_rates_to_angular_velocity(angles, eye[..., i]) for i in range(3)], -1)


def angular_velocity_to_euler_rates(angles: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Euler-angle rates giving the angular velocity ω (inverse of E; singular at θ2 = ±90°)."""
    return np.linalg.solve(euler_rate_matrix(angles), omega[..., None])[..., 0]


def angular_acceleration_to_euler_accelerations(
    angles: np.ndarray, rates: np.ndarray, omega_dot: np.ndarray
) -> np.ndarray:
    """Euler-angle accelerations giving dω/dt at the given angles and rates: E⁻¹(ω̇ − Ė q')."""
    bias = euler_rates_to_angular_acceleration(angles, rates, np.zeros_like(rates))
    return np.linalg.solve(euler_rate_matrix(angles), (omega_dot - bias)[..., None])[..., 0]


# -- cross products -----------------------------------------------------------------------------


_F64 = np.dtype(np.float64)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors without np.cross's per-call overhead (per-tick paths).

    float64 arrays are multiplied out as Python floats (the same IEEE products as numpy's
    scalars, at a fraction of their cost); anything else as it comes."""
    if type(a) is np.ndarray and type(b) is np.ndarray and a.dtype == _F64 == b.dtype:
        (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    else:
        (a0, a1, a2), (b0, b1, b2) = a, b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def skew(v: np.ndarray) -> np.ndarray:
    """[v]× with skew(a) @ b == a × b: pinocchio's C++ (0.2 µs against numpy's 1 µs)."""
    return _pinocchio().skew(v)
