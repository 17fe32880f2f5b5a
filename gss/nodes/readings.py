"""A plant's readings as messages and back: the sensors and truth the plant node publishes, and
the sensor reading the stabilizer node hands to its step."""

from __future__ import annotations

import numpy as np

from gss.schema import SENSORS, TRUTH, Message
from robot_io.plant_types import GroundTruth, SensorReading
from robot_io.plants import Plant


def fill_sensors(buf: np.ndarray, r: SensorReading) -> np.ndarray:
    """The sensors message data of a reading, in schema order."""
    s = SENSORS.slices
    buf[s["joint_pos"]] = r.joint_pos
    buf[s["gyro"]] = r.gyro
    buf[s["accel"]] = r.accel
    buf[s["ft_left"]] = r.ft[0]
    buf[s["ft_right"]] = r.ft[1]
    return buf


def sensor_reading(msg: Message) -> SensorReading:
    """The reading a sensors message carries (the inverse of `fill_sensors`)."""
    ft = np.stack([msg["ft_left"], msg["ft_right"]])
    return SensorReading(msg.tick, msg.sim_time, msg["joint_pos"], msg["gyro"], msg["accel"], ft)


def device_truth(plant: Plant) -> GroundTruth:
    """A truth record for a plant without ground truth: only the failure verdict is known."""

    def nan(n: int) -> np.ndarray:
        return np.full(n, np.nan)

    return GroundTruth(
        tick=plant.tick,
        sim_time=plant.tick * plant.config.control_dt,
        base_pos=nan(3),
        base_quat=nan(4),
        base_lin_vel=nan(3),
        base_ang_vel=nan(3),
        joint_pos=nan(12),
        joint_vel=nan(12),
        joint_torque=nan(12),
        com=nan(3),
        com_vel=nan(3),
        zmp=nan(3),
        normal_force=float("nan"),
        flip=nan(2),
        support_margin=float("nan"),
        failed=bool(plant.failed),
        failure_code=int(plant.failure_code),
        failure_time=float(plant.failure_time),
    )


def fill_truth(buf: np.ndarray, t: GroundTruth) -> np.ndarray:
    """The truth message data of the plant's ground truth, in schema order."""
    for name, sl in TRUTH.slices.items():
        buf[sl] = getattr(t, name)
    return buf
