"""A data-generation controller that switches between Table 5 controllers and levels at random.

Values learned from whole episodes of one controller are valid only where that controller went
(DESIGN §20); switching inside episodes gives the learner transitions where one controller takes
over from another's state. The switch times and choices come from the episode's controller
generator, so an episode is reproducible from its seed.
"""

from __future__ import annotations

import numpy as np

from gss.control.controllers import CONTROLLER_NAMES, BalanceController, applies
from robot_io.kinematics import RobotKinematics

MEAN_HOLD_S = 1.0  # mean time between switches
MIN_HOLD_S = 0.25  # shortest stretch of one controller


def switch_candidates(motion_stance: str) -> list[str]:
    """The Table 5 controllers that apply to a motion (foot families need a swing foot)."""
    return [c for c in CONTROLLER_NAMES if applies(c, motion_stance)]


class SwitchingController(BalanceController):
    """One balance controller whose family and level change at random times (bumpless)."""

    def __init__(
        self,
        motion_name: str,
        kin: RobotKinematics | None = None,
        motion=None,
        dt: float = 0.005,
        mean_hold: float = MEAN_HOLD_S,
        min_hold: float = MIN_HOLD_S,
    ) -> None:
        if not (mean_hold > 0 and 0 < min_hold <= mean_hold):
            raise ValueError("need 0 < min_hold <= mean_hold")
        self.candidates = switch_candidates(motion_name)
        self.mean_hold, self.min_hold = mean_hold, min_hold
        self._rng = np.random.default_rng(0)
        self._next_switch = 0
        super().__init__(self.candidates[0], kin, motion, dt)
        self.name = "switch"
        self.history: list[tuple[int, str]] = []

    def reset(self, rng: np.random.Generator | None = None) -> None:
        super().reset(rng)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.history = []
        self._pick()

    def _pick(self) -> None:
        choice = self.candidates[int(self._rng.integers(len(self.candidates)))]
        self.switch(choice)
        self.name = "switch"
        self.history.append((self.tick, choice))
        hold = self.min_hold + self._rng.exponential(self.mean_hold - self.min_hold)
        self._next_switch = self.tick + max(1, int(round(hold / self.dt)))

    def command(self, platform_pose, platform_vel, platform_acc, x=None):
        if self.tick >= self._next_switch:
            self._pick()
        return super().command(platform_pose, platform_vel, platform_acc, x)
