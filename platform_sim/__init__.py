"""platform_sim: the training platform's seeded random motion and impact perturbations."""

from platform_sim.impacts import ImpactConfig, ImpactSchedule, draw_schedule, unit_pulse
from platform_sim.motion import (
    MIN_MOVE_TIME,
    PlatformMotion,
    PlatformState,
    PlatformTrajectory,
    euler_rates_to_angular_acceleration,
    euler_rates_to_angular_velocity,
    euler_to_quaternion,
    generate_motion,
)
from platform_sim.presets import AXIS_NAMES, PRESETS, PlatformPreset, get_preset

__all__ = [
    "AXIS_NAMES",
    "MIN_MOVE_TIME",
    "PRESETS",
    "ImpactConfig",
    "ImpactSchedule",
    "PlatformMotion",
    "PlatformPreset",
    "PlatformState",
    "PlatformTrajectory",
    "draw_schedule",
    "euler_rates_to_angular_acceleration",
    "euler_rates_to_angular_velocity",
    "euler_to_quaternion",
    "generate_motion",
    "get_preset",
    "unit_pulse",
]
