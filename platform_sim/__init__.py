"""platform_sim: the training platform's seeded random motion and impact perturbations."""

from platform_sim.impacts import ImpactConfig, ImpactSchedule, draw_schedule, unit_pulse
from platform_sim.motion import (
    MIN_MOVE_TIME,
    PlatformMotion,
    PlatformState,
    PlatformTrajectory,
    generate_motion,
)
from platform_sim.presets import PRESETS, PlatformPreset, get_preset

__all__ = [
    "MIN_MOVE_TIME",
    "PRESETS",
    "ImpactConfig",
    "ImpactSchedule",
    "PlatformMotion",
    "PlatformPreset",
    "PlatformState",
    "PlatformTrajectory",
    "draw_schedule",
    "generate_motion",
    "get_preset",
    "unit_pulse",
]
