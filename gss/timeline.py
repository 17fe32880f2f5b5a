"""When things happen in an episode: the single-leg stance's lift-off, the platform's start and
the tick at which a command acts.

Single-leg stance is a stance on the moving platform (the paper's Section 5), not a lift-off into
a platform that is already moving: the platform holds still while the robot shifts its weight
onto one leg and lifts the other foot, and starts its random motion once the robot has settled.
The episode's `duration` is the platform motion that follows, so a 20 s single-leg episode has
20 s of platform motion like the other motions (see docs/motions.md). Light on purpose: nodes
that only count ticks import it without the kinematics.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

T = TypeVar("T")

# Single-leg stance: still, then the CoM moves over the stance sole, then the other foot lifts.
SINGLE_HOLD_S = 0.5
SINGLE_SHIFT_S = 1.5
SINGLE_LIFT_S = 0.5
# On one leg, still, before the platform starts: the lift's transient has died out by then.
SINGLE_SETTLE_S = 0.5


# Commands act one tick after the sensors they were computed from, as on the robot: the plant
# steps k -> k+1 with the command of tick k-1 while the stabilizer computes command(k) from
# sensors(k). It gives the stabilizer a whole control period in real time, and the plant and the
# stabilizer run side by side in co-simulation; 0 applies command(k) at once (the first layer's
# timing). Every runner uses the same delay: see docs/timing.md.
COMMAND_DELAY = 1
COMMAND_DELAYS = (0, 1)


def platform_start(motion: str) -> float:
    """Seconds the platform holds still at the start of an episode of `motion`."""
    if motion == "single":
        return SINGLE_HOLD_S + SINGLE_SHIFT_S + SINGLE_LIFT_S + SINGLE_SETTLE_S
    return 0.0


def check_command_delay(delay: object) -> None:
    """ValueError unless `delay` is one of COMMAND_DELAYS (ticks)."""
    if type(delay) is not int or delay not in COMMAND_DELAYS:
        raise ValueError(f"command_delay must be one of {COMMAND_DELAYS} ticks, got {delay!r}")


class CommandPipe(Generic[T]):
    """The commands computed but not yet applied, for a runner that holds every command itself.

    ``push(command(k))`` returns the command that drives the step k -> k+1: command(k - delay),
    or the hold command the pipe was filled with for the first `delay` ticks.
    """

    def __init__(self, delay: int, hold: T) -> None:
        check_command_delay(delay)
        self._queue: deque[T] = deque([hold] * delay)

    def push(self, command: T) -> T:
        self._queue.append(command)
        return self._queue.popleft()

    @property
    def pending(self) -> list[T]:
        """The commands still to be applied, oldest first."""
        return list(self._queue)
