"""What an episode is: the one description every runner reads, and what follows from its seed.

`EpisodeSpec` is the `[episode]` section of a run's configuration (gss.run_config), the unit of
the batch studies and the argument of the one-process runner: the values that decide the
trajectories. Everything random in an episode is drawn from its seed through `episode_rngs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gss.catalog import CONTROL_DT, IMPACTS, MOTIONS, applies, check_controller
from gss.timeline import COMMAND_DELAY, check_command_delay, platform_start

if TYPE_CHECKING:  # (imported where used: the description itself loads neither)
    from gss.motions import ReferenceMotion
    from platform_sim.motion import PlatformTrajectory


@dataclass(frozen=True)
class EpisodeSpec:
    """What is simulated; every field has a default, so `EpisodeSpec()` is a valid episode."""

    preset: str = "table9-row1"
    seed: int = 0
    duration: float = 10.0  # s of platform motion, after the motion's still lead-in
    impact: str = "none"  # IMPACTS; None is read as "none"
    sensor_noise: bool = True
    stop_on_failure: bool = True
    controller: str = "fixed"  # TC1 … FB3, track1..3, fixed, switch, gss, gss:MODEL
    motion: str = "double"
    command_delay: int = COMMAND_DELAY  # ticks from a command's sensors to its step (timeline)

    def __post_init__(self) -> None:
        if self.impact is None:
            object.__setattr__(self, "impact", "none")

    def validate(self) -> None:
        """ValueError naming the field that is wrong."""
        from platform_sim.presets import get_preset

        try:
            get_preset(self.preset)
        except ValueError as err:
            raise ValueError(f"preset: {err}") from None
        try:
            check_controller(self.controller)
        except ValueError as err:
            raise ValueError(f"controller: {err}") from None
        if self.motion not in MOTIONS:
            raise ValueError(f"motion: unknown value {self.motion!r}; valid: {', '.join(MOTIONS)}")
        if not applies(self.controller, self.motion):
            raise ValueError(
                f"controller: {self.controller} does not apply to the {self.motion} motion "
                "(the foot families need a swing foot)"
            )
        if not (math.isfinite(self.duration) and self.duration >= CONTROL_DT):
            raise ValueError(
                f"duration must be at least one tick ({CONTROL_DT} s), got {self.duration}"
            )
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.impact not in IMPACTS:
            raise ValueError(f"impact: unknown value {self.impact!r}; valid: {', '.join(IMPACTS)}")
        check_command_delay(self.command_delay)

    @property
    def ticks(self) -> int:
        """Control ticks of the episode (its platform trajectory has samples 0..ticks)."""
        return episode_ticks(self.duration, CONTROL_DT, self.motion)


def episode_ticks(duration: float, dt: float, motion: str = "double") -> int:
    """Control ticks in an episode: the platform trajectory has samples 0..n (generate_motion),
    after the motion's still lead-in (gss.timeline.platform_start)."""
    return int(math.floor(duration / dt + 1e-9)) + int(round(platform_start(motion) / dt))


def episode_rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per consumer, all derived from the episode seed."""
    names = ("platform", "sensors", "plan", "controller")
    children = np.random.SeedSequence(int(seed)).spawn(len(names))
    return {n: np.random.default_rng(s) for n, s in zip(names, children, strict=True)}


def platform_trajectory(spec: EpisodeSpec, dt: float = CONTROL_DT) -> PlatformTrajectory:
    """The platform motion (with its impacts) of an episode, drawn from its seed alone, after
    the motion's still lead-in (gss.timeline: the single-leg stance settles first)."""
    from platform_sim.impacts import ImpactConfig
    from platform_sim.motion import delayed, generate_motion

    impacts = None if spec.impact == "none" else ImpactConfig(kind=spec.impact)
    rng = episode_rngs(spec.seed)["platform"]
    traj = generate_motion(spec.preset, rng, spec.duration, dt, impacts)
    return delayed(traj, round(platform_start(spec.motion) / dt))


def episode_motion(motion: str, seed: int, duration: float) -> ReferenceMotion:
    """The reference motion of an episode, from its seed, covering the lead-in and `duration`."""
    from gss.motions import make_motion

    return make_motion(motion, episode_rngs(seed)["plan"], duration + platform_start(motion))
