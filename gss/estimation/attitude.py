"""Torso attitude and angular rate: gyro integration corrected by the flat-foot kinematic attitude.

An error-state Kalman filter (filterpy) on [δθ, δb]: the attitude error in the torso frame and the
gyro bias error. The gyro (minus the estimated bias) propagates the attitude; the attitude the
encoders imply when the stance sole lies flat on the platform corrects it. The correction can be
down-weighted tick by tick: while the support zone flips, the flat-foot attitude is wrong by the
flip, and the gyro-propagated attitude then carries the truth alone. The rotation between the two
is the flip estimate (see `Estimator`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from filterpy.kalman import KalmanFilter


def small_inverse(s: np.ndarray) -> np.ndarray:
    """Inverse of a 1×1, 2×2 or 3×3 matrix by cofactors (filterpy's `inv` hook).

    np.linalg.inv costs a few µs of dispatch per call on matrices this small; the Kalman
    filters here invert one per update, every tick.
    """
    n = s.shape[0]
    if n == 1:
        return 1.0 / s
    if n == 2:
        a, b, c, d = s.ravel().tolist()
        return np.array([[d, -b], [-c, a]]) / (a * d - b * c)
    if n != 3:
        return np.linalg.inv(s)
    (a, b, c), (d, e, f), (g, h, i) = s.tolist()
    co_a, co_b, co_c = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co_a + b * co_b + c * co_c
    return (
        np.array(
            [
                [co_a, c * h - b * i, b * f - c * e],
                [co_b, a * i - c * g, c * d - a * f],
                [co_c, b * g - a * h, a * e - b * d],
            ]
        )
        / det
    )


class AttitudeFilter:
    """Error-state KF: torso rotation (world ← torso) and gyro bias.

    Noise parameters are standard deviations: `gyro_noise` per gyro sample (rad/s),
    `bias_sigma` the prior bias spread (rad/s), `bias_walk` the bias random walk (rad/s/√s),
    `kinematic_noise` the flat-foot attitude error per axis (rad) at full weight.

    With `steady_state`, once the filter has settled (`start_ticks` of full updates after a
    reset, for the bias to converge) it corrects with filterpy's fixed-gain update_steadystate
    and skips the covariance prediction; any down-weighted measurement returns it to full
    predict/update for `settle_ticks`, so the gain and covariance follow a flip and its recovery.
    """

    def __init__(
        self,
        dt: float,
        gyro_noise: float,
        bias_sigma: float,
        bias_walk: float = 1e-4,
        kinematic_noise: float = 2e-3,
        attitude_sigma: float = np.radians(1.0),
        process_floor: float = 2e-5,
        steady_state: bool = True,
        start_ticks: int = 600,
        settle_ticks: int = 100,
    ) -> None:
        self.dt = float(dt)
        self.steady_state = steady_state
        self.start_ticks = int(start_ticks)
        self.settle_ticks = int(settle_ticks)
        self.kinematic_noise = float(kinematic_noise)
        self._bias_sigma = float(bias_sigma)
        self._attitude_sigma = float(attitude_sigma)
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.inv = small_inverse
        kf.x = np.zeros(6)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        q_att = (gyro_noise * self.dt) ** 2 + process_floor**2
        q_bias = bias_walk**2 * self.dt
        kf.Q = np.diag([q_att] * 3 + [q_bias] * 3)
        self._F = np.eye(6)
        self._F[:3, 3:] = -self.dt * np.eye(3)
        self._R0 = np.eye(3) * self.kinematic_noise**2
        self._kf = kf
        self.reset(np.eye(3))

    def reset(self, rotation: np.ndarray, bias: np.ndarray | None = None) -> None:
        """Start at a known attitude; the bias prior is zero with `bias_sigma` spread."""
        self.rotation = np.array(rotation, float)
        self.bias = np.zeros(3) if bias is None else np.array(bias, float)
        self._last_rate: np.ndarray | None = None
        self._gyro = self.bias.copy()
        kf = self._kf
        kf.x = np.zeros(6)
        kf.P = np.diag([self._attitude_sigma**2] * 3 + [self._bias_sigma**2] * 3)
        self._countdown = self.start_ticks
        self.last_residual = np.zeros(3)

    def predict(self, gyro: np.ndarray) -> None:
        """Propagate over one tick with the new gyro sample (trapezoid with the previous one)."""
        self._gyro = gyro
        rate = gyro - self.bias
        mid = rate if self._last_rate is None else 0.5 * (rate + self._last_rate)
        self._last_rate = rate
        step = pin.exp3(mid * self.dt)
        self.rotation = self.rotation @ step
        if not self.steady_state or self._countdown > 0:
            self._F[:3, :3] = step.T
            self._kf.predict(F=self._F)

    def residual(self, rotation_measured: np.ndarray) -> np.ndarray:
        """Torso-frame rotation vector from the estimate to a measured attitude."""
        return pin.log3(self.rotation.T @ rotation_measured)

    def correct(
        self,
        rotation_measured: np.ndarray,
        weight: float = 1.0,
        residual: np.ndarray | None = None,
    ) -> np.ndarray:
        """Fuse an attitude measurement whose noise is `kinematic_noise` / √weight.

        Returns the residual before the update (pass it in if already computed); with
        weight ≤ 1e-4 the measurement is ignored and only the residual is returned.
        """
        r = self.residual(rotation_measured) if residual is None else residual
        self.last_residual = r
        if weight < 1.0:
            self._countdown = max(self._countdown, self.settle_ticks)
        if weight <= 1e-4:
            return r
        kf = self._kf
        if self.steady_state and self._countdown <= 0:
            kf.update_steadystate(r)
        else:
            self._countdown -= 1
            kf.update(r, R=self._R0 / weight, H=kf.H)  # (H given: z is used as it is)
        dx = kf.x
        self.rotation = self.rotation @ pin.exp3(dx[:3])
        self.bias = self.bias + dx[3:]
        kf.x = np.zeros(6)
        return r

    @property
    def rate_body(self) -> np.ndarray:
        """Angular velocity in the torso frame: the last gyro sample minus the bias estimate."""
        return self._gyro - self.bias

    @property
    def rate_world(self) -> np.ndarray:
        """Angular velocity in the world frame (bias-corrected gyro)."""
        return self.rotation @ self.rate_body

    @property
    def covariance(self) -> np.ndarray:
        return self._kf.P
