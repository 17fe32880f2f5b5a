"""When the simulated robot has fallen: the plant's failure judge and what it remembers.

Why an object of its own: the first failure's reason and time and the airborne count are state
that a plant snapshot must carry; the plant copies the whole object, nothing is listed by hand.
"""

from __future__ import annotations

import math

import numpy as np

from robot_io.plant_types import (
    FAILURE_FLIP,
    FAILURE_LINK_CONTACT,
    FAILURE_NO_CONTACT,
    FAILURE_NONE,
    GroundTruth,
)

FLIP_LIMIT = np.radians(45.0)
AIRBORNE_LIMIT_S = 0.1


class FailureMonitor:
    """Failure: flip over 45°, a non-sole link on the platform, or airborne for 0.1 s.

    The first failure sticks: its code and the tick time it was judged at.
    """

    def __init__(self, control_dt: float) -> None:
        self.control_dt = control_dt
        self.reset()

    def reset(self) -> None:
        self.code = FAILURE_NONE
        self.time = float("nan")
        self.airborne_ticks = 0

    @property
    def failed(self) -> bool:
        return self.code != FAILURE_NONE

    def link_contact(self) -> None:
        """A link other than a sole touched the platform (seen during a physics step)."""
        if self.code == FAILURE_NONE:
            self.code = FAILURE_LINK_CONTACT

    def judge(self, flip: np.ndarray, in_contact: bool, sim_time: float) -> None:
        """The end-of-tick verdict from the flip angles and whether any sole carried load."""
        self.airborne_ticks = 0 if in_contact else self.airborne_ticks + 1
        if self.code == FAILURE_NONE:
            if np.max(np.abs(flip)) > FLIP_LIMIT:
                self.code = FAILURE_FLIP
            elif self.airborne_ticks * self.control_dt >= AIRBORNE_LIMIT_S:
                self.code = FAILURE_NO_CONTACT
        if self.code != FAILURE_NONE and math.isnan(self.time):
            self.time = sim_time

    def stamp(self, truth: GroundTruth) -> None:
        """Write the verdict so far into a tick's ground truth."""
        truth.failed = self.failed
        truth.failure_code = self.code
        truth.failure_time = self.time


__all__ = ["AIRBORNE_LIMIT_S", "FLIP_LIMIT", "FailureMonitor"]
