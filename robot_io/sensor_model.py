"""The simulated robot's sensors: what encoders, torso IMU and sole F/T report of the true state.

Why an object of its own: its noise generator, per-episode biases and the IMU's previous velocity
are the plant's sensor state; a plant snapshot copies the whole object, so state added here is
saved and restored without being listed anywhere.
"""

from __future__ import annotations

import numpy as np

from robot_io.plant_types import SensorReading
from robot_io.robot_model import N_JOINTS, SensorSpec


class SensorModel:
    """Quantised encoders, an IMU with noise and per-episode bias, sole F/T with noise.

    With `noise` off the readings are the true values (encoders still quantised), but `reset`
    draws the biases all the same, so a seed consumes its generator identically either way.
    """

    def __init__(self, spec: SensorSpec, gravity: float, noise: bool = True) -> None:
        self.spec = spec
        self.noise = noise
        self._gravity = np.array([0, 0, -gravity])
        self.rng: np.random.Generator | None = None  # set by reset
        self.gyro_bias = np.zeros(3)
        self.accel_bias = np.zeros(3)
        self.prev_imu_vel = np.zeros(3)

    def reset(self, seed: int | np.random.Generator, imu_vel: np.ndarray) -> None:
        """New episode: the noise generator from `seed`, biases drawn from it, IMU at rest.

        `imu_vel` is the IMU point's world velocity now (the accelerometer differentiates it).
        """
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.rng = rng
        self.gyro_bias = rng.normal(0, self.spec.gyro_bias_sigma, 3)
        self.accel_bias = rng.normal(0, self.spec.accel_bias_sigma, 3)
        if not self.noise:
            self.gyro_bias[:] = 0
            self.accel_bias[:] = 0
        self.prev_imu_vel = imu_vel

    def read(
        self,
        tick: int,
        sim_time: float,
        joint_pos: np.ndarray,
        torso_rot: np.ndarray,
        torso_omega: np.ndarray,
        imu_vel: np.ndarray,
        ft: np.ndarray,
        dt: float,
    ) -> SensorReading:
        """The reading of one tick from the true joint angles, torso rotation (world ← torso)
        and world angular velocity, the IMU point's world velocity (`dt` after the previous
        one) and the true sole wrenches (2, 6)."""
        spec, rng, noisy = self.spec, self.rng, self.noise
        if rng is None:
            raise RuntimeError("reset the sensor model before reading")
        res = spec.encoder_resolution
        enc = joint_pos + (rng.normal(0, spec.encoder_noise, N_JOINTS) if noisy else 0.0)
        enc = np.round(enc / res) * res
        accel_world = (imu_vel - self.prev_imu_vel) / dt
        self.prev_imu_vel = imu_vel
        gyro = torso_rot.T @ torso_omega + self.gyro_bias
        accel = torso_rot.T @ (accel_world - self._gravity) + self.accel_bias
        ft_meas = ft.copy()
        if noisy:
            gyro += rng.normal(0, spec.gyro_noise, 3)
            accel += rng.normal(0, spec.accel_noise, 3)
            ft_meas[:, :3] += rng.normal(0, spec.ft_force_noise, (2, 3))
            ft_meas[:, 3:] += rng.normal(0, spec.ft_torque_noise, (2, 3))
        return SensorReading(tick, sim_time, enc, gyro, accel, ft_meas)


__all__ = ["SensorModel"]
