"""When things happen in an episode: the single-leg stance's lift-off and the platform's start.

Single-leg stance is a stance on the moving platform (the paper's Section 5), not a lift-off into
a platform that is already moving: the platform holds still while the robot shifts its weight
onto one leg and lifts the other foot, and starts its random motion once the robot has settled.
The episode's `duration` is the platform motion that follows, so a 20 s single-leg episode has
20 s of platform motion like the other motions (see docs/motions.md). Light on purpose: nodes
that only count ticks import it without the kinematics.
"""

from __future__ import annotations

# Single-leg stance: still, then the CoM moves over the stance sole, then the other foot lifts.
SINGLE_HOLD_S = 0.5
SINGLE_SHIFT_S = 1.5
SINGLE_LIFT_S = 0.5
# On one leg, still, before the platform starts: the lift's transient has died out by then.
SINGLE_SETTLE_S = 0.5


def platform_start(motion: str) -> float:
    """Seconds the platform holds still at the start of an episode of `motion`."""
    if motion == "single":
        return SINGLE_HOLD_S + SINGLE_SHIFT_S + SINGLE_LIFT_S + SINGLE_SETTLE_S
    return 0.0
