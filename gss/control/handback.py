"""Bumpless hand-back of the swing foot to its plan after a stretch in which it was free.

A foot family (FC, FE, FB) leaves some or all of the six swing-foot rows free while it balances
with the swing leg; the foot then drifts off its planned trajectory (FE: about 6 cm in 0.35 s of
stepping). When a row is tracked again (the landing guard, or the learned stabilizer switching
to a torso family), a step back onto the plan is a jolt that felled FE in stepping. Instead
the tracked target is the plan plus an offset that starts at the foot's actual error and rate
and decays along a quintic to zero (zero rate and acceleration) by the planned touchdown, or
within MAX_BLEND_S. Rotation rows use the rotation vector taking the plan to the actual
attitude, composed on the left as `rotation_error` defines it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from gss.control.adjustments import Target
from gss.control.task_model import TaskState, rotation_error

MIN_BLEND_S = 0.05  # a hand-back right at touchdown still gets a few ticks to settle
MAX_BLEND_S = 0.5  # the longest blend (no touchdown ahead, or a long guard)


def quintic_decay(
    d0: np.ndarray, v0: np.ndarray, t: np.ndarray, duration: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offset, rate and acceleration of a quintic from (d0, v0, 0) at t=0 to (0, 0, 0) at T.

    Vectorised over rows; past T everything is zero.
    """
    T = np.maximum(duration, 1e-9)
    s = np.clip(t / T, 0.0, 1.0)
    s2, s3 = s * s, s * s * s
    h0 = 1 - 10 * s3 + 15 * s3 * s - 6 * s3 * s2
    h1 = s - 6 * s3 + 8 * s3 * s - 3 * s3 * s2
    dh0 = -30 * s2 + 60 * s3 - 30 * s3 * s
    dh1 = 1 - 18 * s2 + 32 * s3 - 15 * s3 * s
    ddh0 = -60 * s + 180 * s2 - 120 * s3
    ddh1 = -36 * s + 96 * s2 - 60 * s3
    live = t < T
    d = np.where(live, d0 * h0 + v0 * T * h1, 0.0)
    v = np.where(live, (d0 * dh0 + v0 * T * dh1) / T, 0.0)
    a = np.where(live, (d0 * ddh0 + v0 * T * ddh1) / (T * T), 0.0)
    return d, v, a


class SwingHandback:
    """Per swing row: follow the foot while the row is free, blend back once it is tracked."""

    def __init__(self, dt: float, longest: float = MAX_BLEND_S) -> None:
        self.dt, self.longest = dt, longest
        self.reset()

    def reset(self) -> None:
        self._stance: tuple[str, ...] | None = None
        self._free = np.zeros(6, dtype=bool)  # the row was free last tick
        self._start = np.zeros(6)  # time the blend of each row began
        self._length = np.zeros(6)  # its duration (0: no blend)
        self._d0 = np.zeros(6)
        self._v0 = np.zeros(6)
        self.t = 0.0

    def target(self, target: Target, state: TaskState, tracked: np.ndarray) -> Target:
        """The target with the swing rows' plan shifted by the live blends.

        tracked (6,) bool: the swing rows the controller tracks this tick.
        """
        self.t += self.dt
        if target.stance != self._stance:  # touchdown or lift-off: the plan is the contact
            self.reset()
            self._stance = target.stance
            self.t = self.dt
        if len(target.stance) == 2:
            return target
        resumed = tracked & self._free
        if resumed.any():
            err = np.concatenate(
                [
                    state.swing_pos - target.swing_pos,
                    rotation_error(state.swing_rot, target.swing_rot),
                ]
            )
            rate = state.swing_vel - target.swing_vel
            length = float(np.clip(target.touchdown_in, MIN_BLEND_S, self.longest))
            self._d0 = np.where(resumed, err, self._d0)
            self._v0 = np.where(resumed, rate, self._v0)
            self._start = np.where(resumed, self.t, self._start)
            self._length = np.where(resumed, length, self._length)
        self._free = ~tracked
        elapsed = self.t - self._start
        self._length = np.where(elapsed >= self._length, 0.0, self._length)  # finished blends
        blending = tracked & (self._length > 0)
        if not blending.any():
            return target
        d, v, a = quintic_decay(self._d0, self._v0, elapsed, self._length)
        d, v, a = (np.where(blending, z, 0.0) for z in (d, v, a))
        return dataclasses.replace(
            target,
            swing_pos=target.swing_pos + d[:3],
            swing_rot=pin.exp3(d[3:]) @ target.swing_rot,
            swing_vel=target.swing_vel + v,
            swing_acc=target.swing_acc + a,
        )
