"""Horizontal CoM position and velocity: the linear inverted pendulum fused with kinematics and ZMP.

A filterpy KalmanFilter on each horizontal axis's state [c, ċ, p_zmp]:

    c̈ = ω² (c − p_zmp) + u,    ṗ_zmp = white noise,    ω² = g_n / z_c,

measured by the encoder-kinematic CoM c_kin and the F/T ZMP. The kinematic CoM pins the position;
the ZMP, through the pendulum, gives the acceleration, so the velocity comes out of the model
instead of a noisy difference. `u` carries what the plain LIPM leaves out on a moving, tilted
platform (gravity along the tilted support plane, frame acceleration); g_n is the specific force
normal to the support plane (g on a still, level floor). The transition is the exact zero-order-
hold discretisation for the current ω², recomputed every tick because z_c and g_n change.

Both axes have the same model, noise and prior, so their covariances and gains are equal tick for
tick: filterpy propagates them once, on the x axis, and the y axis's state takes the same
transition and gain (the numbers a second filter would compute, at half the cost; see
docs/timing.md).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from gss.estimation.attitude import small_inverse


def lipm_transition(omega2: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, G): x' = F x + G u for the state [c, ċ, p] with p and u held over the step."""
    w = math.sqrt(omega2)
    ch, sh = math.cosh(w * dt), math.sinh(w * dt)
    f = np.array([[ch, sh / w, 1.0 - ch], [w * sh, ch, -w * sh], [0.0, 0.0, 1.0]])
    g = np.array([[(ch - 1.0) / omega2], [sh / w], [0.0]])
    return f, g


class LipmFilter:
    """The LIPM Kalman filter of both horizontal axes, with shared timing and noise parameters.

    Standard deviations: `kinematic_noise` of c_kin (m), `zmp_noise` of the measured ZMP (m),
    `accel_noise` of the pendulum model's acceleration error (m/s², e.g. the neglected rate of
    angular momentum), `zmp_rate` of the ZMP's random walk (m/s).

    With `steady_state` the filter uses filterpy's fixed-gain steps (predict_steadystate /
    update_steadystate: the transition is still exact, the covariance is not propagated)
    while nothing changes; a change of measurement weights, or of ω² by more than
    `omega2_tolerance`, runs the full predict/update for `settle_ticks`, which refreshes the
    gain. Standing, that is most ticks, and it halves the filter's per-tick cost.
    """

    def __init__(
        self,
        dt: float,
        kinematic_noise: float = 1e-3,
        zmp_noise: float = 3e-3,
        accel_noise: float = 0.3,
        zmp_rate: float = 1.0,
        steady_state: bool = True,
        settle_ticks: int = 40,
        omega2_tolerance: float = 0.1,
    ) -> None:
        self.dt = float(dt)
        self.steady_state = steady_state
        self.settle_ticks = int(settle_ticks)
        self.omega2_tolerance = float(omega2_tolerance)
        self.accel_noise = float(accel_noise)
        self.zmp_rate = float(zmp_rate)
        self._r_kin = float(kinematic_noise) ** 2
        self._r_zmp = float(zmp_noise) ** 2
        kf = KalmanFilter(dim_x=3, dim_z=2)
        kf.inv = small_inverse
        kf.x = np.zeros(3)
        kf.H = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        self.kf = kf  # the x axis; its covariance and gain are the y axis's too
        self._y = np.zeros(3)  # the y axis's state [c, ċ, p]
        self._omega2 = 9.81 / 0.5
        self._q_full = self._q(self.accel_noise)
        self._r_full = np.diag([self._r_kin, self._r_zmp])
        self.reset(np.zeros(2), np.zeros(2))

    def _q(self, accel_noise: float) -> np.ndarray:
        t = self.dt
        va = accel_noise**2
        q = np.zeros((3, 3))
        q[0, 0] = 0.25 * t**4 * va
        q[0, 1] = q[1, 0] = 0.5 * t**3 * va
        q[1, 1] = t * t * va
        q[2, 2] = (self.zmp_rate * t) ** 2
        return q

    def reset(
        self, com_xy: np.ndarray, zmp_xy: np.ndarray, vel_xy: np.ndarray | None = None
    ) -> None:
        """Start at the given CoM, ZMP and velocity (zero by default)."""
        vel = np.zeros(2) if vel_xy is None else vel_xy
        self.kf.x = np.array([com_xy[0], vel[0], zmp_xy[0]], float)
        self._y = np.array([com_xy[1], vel[1], zmp_xy[1]], float)
        self.kf.P = np.diag([self._r_kin, 0.05**2, self._r_zmp])
        self.kf.K = np.zeros((3, 2))
        self._countdown = self.settle_ticks
        self._omega2_ref = 0.0

    def shift(self, delta_xy: np.ndarray) -> None:
        """Move CoM and ZMP by `delta_xy` (the support frame moved), keeping velocities."""
        self.kf.x = self.kf.x + np.array([delta_xy[0], 0.0, delta_xy[0]])
        self._y = self._y + np.array([delta_xy[1], 0.0, delta_xy[1]])

    def step(
        self,
        com_kin_xy: np.ndarray,
        zmp_xy: np.ndarray,
        omega2: float,
        accel_input_xy: np.ndarray,
        zmp_weight: float = 1.0,
        model_weight: float = 1.0,
    ) -> None:
        """Predict over one tick, then fuse c_kin and the ZMP.

        `zmp_weight` in [0, 1] scales the trust in the ZMP measurement (0: no usable ZMP);
        `model_weight` scales the trust in the pendulum model (0 while the support zone flips,
        when the LIPM does not hold and the filter should follow the kinematics).
        """
        self._omega2 = omega2
        f, g = lipm_transition(omega2, self.dt)
        nominal = model_weight == 1.0 and zmp_weight == 1.0
        if not nominal or abs(omega2 - self._omega2_ref) > self.omega2_tolerance * omega2:
            self._countdown = self.settle_ticks
            self._omega2_ref = omega2
        kf = self.kf
        z_x = np.array([com_kin_xy[0], zmp_xy[0]])
        if self.steady_state and self._countdown <= 0:
            kf.F = f
            kf.predict_steadystate(u=accel_input_xy[0:1], B=g)
            kf.update_steadystate(z_x)
        else:
            self._countdown -= 1
            if nominal:
                q, r = self._q_full, self._r_full
            else:
                q = self._q(self.accel_noise / math.sqrt(max(model_weight, 1e-4)))
                r = np.diag([self._r_kin, self._r_zmp / max(zmp_weight, 1e-8)])
            kf.predict(u=accel_input_xy[0:1], B=g, F=f, Q=q)
            kf.update(z_x, R=r, H=kf.H)
        # The y axis: filterpy's own state arithmetic, with the transition and gain just used.
        y = np.dot(f, self._y) + np.dot(g, accel_input_xy[1:2])
        self._y = y + np.dot(kf.K, np.array([com_kin_xy[1], zmp_xy[1]]) - np.dot(kf.H, y))

    @property
    def states(self) -> tuple[np.ndarray, np.ndarray]:
        """The x and y axes' states [c, ċ, p]."""
        return self.kf.x, self._y

    @property
    def position(self) -> np.ndarray:
        return np.array([self.kf.x[0], self._y[0]])

    @property
    def velocity(self) -> np.ndarray:
        return np.array([self.kf.x[1], self._y[1]])

    @property
    def zmp(self) -> np.ndarray:
        return np.array([self.kf.x[2], self._y[2]])
