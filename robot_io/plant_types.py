"""What every plant hands out: sensor readings, ground truth and the failure codes.

Why a module of its own: the serial plant, the emulator, the gss nodes and the recorder need
these types without the pybullet simulation; `robot_io.plants` (the `Plant` protocol) and both
plants import them from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FAILURE_NONE, FAILURE_FLIP, FAILURE_LINK_CONTACT, FAILURE_NO_CONTACT = 0, 1, 2, 3
# Also the fall reason codes of the serial protocol's TELEMETRY (docs/serial-protocol.md).
FAILURE_REASONS = {
    FAILURE_NONE: "",
    FAILURE_FLIP: "flip angle over 45 deg",
    FAILURE_LINK_CONTACT: "non-sole link touched the platform",
    FAILURE_NO_CONTACT: "robot left the platform",
}


@dataclass
class SensorReading:
    """What the robot's own sensors report at one tick (no ground truth in here)."""

    tick: int
    sim_time: float
    joint_pos: np.ndarray  # (12,) encoders, rad
    gyro: np.ndarray  # (3,) torso frame, rad/s
    accel: np.ndarray  # (3,) torso frame specific force, m/s²
    ft: np.ndarray  # (2, 6) per leg L, R: force, torque on the foot at the sole frame (sole axes)


@dataclass
class GroundTruth:
    """Simulator state for evaluation and tests; never an input to the stabilizer."""

    tick: int
    sim_time: float
    base_pos: np.ndarray  # torso link origin, world
    base_quat: np.ndarray  # (x, y, z, w)
    base_lin_vel: np.ndarray  # torso origin velocity, world
    base_ang_vel: np.ndarray  # world
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    joint_torque: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    zmp: np.ndarray  # world, from contact points averaged over the tick
    normal_force: float
    flip: np.ndarray  # θ_S1, θ_S2
    support_margin: float  # ZMP distance inside the support zone (< 0: outside)
    # The failure verdict, written by the plant's failure monitor (robot_io.failure).
    failed: bool = False
    failure_code: int = FAILURE_NONE
    failure_time: float = float("nan")
    sole_pos: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    sole_rot: np.ndarray = field(default_factory=lambda: np.tile(np.eye(3), (2, 1, 1)))
    # ZMP on the platform plane relative to the support-zone centre O_S, and the zone's extent
    # [x_min, x_max, y_min, y_max] about O_S (what Fig. 11/15/19 plot the ZMP against).
    zmp_support: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    support_extent: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))

    @property
    def failure_reason(self) -> str:
        return FAILURE_REASONS[self.failure_code]


__all__ = [
    "FAILURE_FLIP",
    "FAILURE_LINK_CONTACT",
    "FAILURE_NONE",
    "FAILURE_NO_CONTACT",
    "FAILURE_REASONS",
    "GroundTruth",
    "SensorReading",
]
