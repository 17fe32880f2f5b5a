"""Impact perturbations on top of the random platform motion (docs/design.md#platform).

Two kinds, timed randomly from the seed:

- "platform": a sudden change of the platform's roll or pitch rate (random axis and sign), a
  velocity pulse of height `rate_step` that ramps up over `ramp` (cycloidal ramp, so acceleration
  and jerk stay finite), holds for `hold` and ramps down again. The pulse's integral displaces the
  platform by rate_step * (ramp + hold); a gentle cycloidal return over `recover` then removes that
  displacement, so successive impacts do not random-walk the platform away. Pose, velocity and
  acceleration stay exact derivatives of each other. The pulse acts on the Euler-angle rate; for
  small angles that is the world angular velocity. With platform impacts the pose (and rate) may
  exceed the preset's limits by the pulse (up to rate_step * (ramp + hold) in angle); the preset
  limits hold for the motion without impacts.
- "push": a horizontal force of `push_force` newtons on the robot's torso for `push_duration`,
  in a random horizontal direction (world frame), carried in the trajectory's `push` column.

`impact` is 1 on the samples where a pulse or push is active (not during the return).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platform_sim.presets import PITCH, ROLL
from robot_io.robot_model import load_params

# Both impact kinds are sized to the robot's weight; the robot parameter file owns it.
ROBOT_WEIGHT_N = load_params().weight
IMPACT_WEIGHT_FRACTION = 0.47  # Section 5.1: impacts of 0.47 x the robot's weight
# Calibrated on the plant (tests/test_plant_physics.py), robot in its nominal 1.3 rad crouch: a
# 12.75°/s roll or pitch rate pulse with a 20 ms ramp changes the contact force on the standing
# robot by a median 0.50 x weight over 8 impacts (0.37–0.81); 12.5°/s gave 0.43, 13°/s 0.52,
# and the 1 rad crouch's 11.75°/s only 0.31: the deeper crouch is the softer spring.
CALIBRATED_RATE_STEP = float(np.deg2rad(12.75))
TWO_PI = 2.0 * np.pi
_BATCH = 32  # draws per batch; fixed, so a longer run extends a shorter one with the same seed


@dataclass(frozen=True)
class ImpactConfig:
    """Impact kind, timing and size. Times in s, `rate_step` in rad/s, `push_force` in N.

    `rate_step` defaults to the calibrated value: the peak change of the contact force on the
    robot is then about 0.47 x its weight; `push_force` is 0.47 x its weight directly.
    """

    kind: str = "platform"
    interval: tuple[float, float] = (1.5, 3.0)
    first_after: float = 1.0
    rate_step: float = CALIBRATED_RATE_STEP
    ramp: float = 0.02
    hold: float = 0.1
    recover: float = 1.0
    axes: tuple[int, ...] = (ROLL, PITCH)
    push_force: float = IMPACT_WEIGHT_FRACTION * ROBOT_WEIGHT_N
    push_duration: float = 0.1

    def __post_init__(self) -> None:
        if self.kind not in ("platform", "push"):
            raise ValueError(f"impact kind must be 'platform' or 'push', got {self.kind!r}")
        lo, hi = (float(v) for v in self.interval)
        object.__setattr__(self, "interval", (lo, hi))
        if not (0.0 < lo <= hi and np.isfinite(hi)):
            raise ValueError(f"impact interval must be 0 < lo <= hi, got {self.interval}")
        if self.first_after < 0:
            raise ValueError(f"first_after must be >= 0, got {self.first_after}")
        if min(self.ramp, self.recover, self.push_duration) <= 0 or self.hold < 0:
            raise ValueError("ramp, recover and push_duration must be > 0, hold >= 0")
        if self.rate_step < 0 or self.push_force < 0:
            raise ValueError("rate_step and push_force must be >= 0 (the sign is random)")
        if not self.axes or any(a not in (3, 4, 5) for a in self.axes):
            raise ValueError(f"impact axes must be angle axes 3..5, got {self.axes}")
        if lo < self.busy_duration:
            raise ValueError(
                f"impact interval lower bound {lo} s is shorter than one impact "
                f"({self.busy_duration} s); impacts would overlap"
            )

    @property
    def active_duration(self) -> float:
        """How long one impact is marked active (pulse or push), s."""
        if self.kind == "push":
            return self.push_duration
        return 2.0 * self.ramp + self.hold

    @property
    def busy_duration(self) -> float:
        """How long one impact affects the signals, including the platform's return, s."""
        return self.push_duration if self.kind == "push" else self.active_duration + self.recover


@dataclass(frozen=True)
class ImpactSchedule:
    """When the impacts start and which way they go (one entry per impact)."""

    times: np.ndarray  # (M,) start times, s
    axis: np.ndarray  # (M,) pose axis of a platform pulse (3 roll, 4 pitch)
    sign: np.ndarray  # (M,) +1 / -1 of a platform pulse
    heading: np.ndarray  # (M,) world-frame direction of a push, rad about z


def draw_schedule(config: ImpactConfig, rng: np.random.Generator, t_end: float) -> ImpactSchedule:
    """Impact times: first in [first_after, first_after + interval_lo], then interval apart.

    Only impacts whose active part ends by `t_end` are kept, so each one is complete.
    """
    lo, hi = config.interval
    axes = np.asarray(config.axes)
    t_next = config.first_after + rng.uniform(0.0, lo)
    times, axis, sign, heading = [], [], [], []
    while t_next + config.active_duration <= t_end:
        gaps = rng.uniform(lo, hi, _BATCH)
        batch_times = t_next + np.concatenate(([0.0], np.cumsum(gaps[:-1])))
        times.append(batch_times)
        axis.append(axes[rng.integers(0, axes.size, _BATCH)])
        sign.append(np.where(rng.random(_BATCH) < 0.5, -1.0, 1.0))
        heading.append(rng.uniform(-np.pi, np.pi, _BATCH))
        t_next = batch_times[-1] + gaps[-1]
    if not times:
        empty = np.zeros(0)
        return ImpactSchedule(empty, np.zeros(0, dtype=np.int64), empty, empty)
    keep = np.concatenate(times) + config.active_duration <= t_end
    return ImpactSchedule(
        np.concatenate(times)[keep],
        np.concatenate(axis)[keep],
        np.concatenate(sign)[keep],
        np.concatenate(heading)[keep],
    )


def unit_pulse(
    tau: np.ndarray, ramp: float, hold: float, recover: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Displacement, rate and acceleration of a unit rate pulse at time `tau` after its start.

    Rate: cycloidal ramp 0 -> 1 over `ramp`, 1 for `hold`, cycloidal ramp 1 -> 0, then a
    cycloidal return of the displacement (ramp + hold) to 0 over `recover`; 0 outside.
    """
    tau = np.asarray(tau, dtype=np.float64)
    p, v, a = np.zeros_like(tau), np.zeros_like(tau), np.zeros_like(tau)
    r, h = ramp, hold
    shift = r + h  # total displacement of the pulse

    up = (tau >= 0) & (tau < r)
    s = tau[up] / r
    p[up] = r * (s * s / 2 + (np.cos(TWO_PI * s) - 1) / TWO_PI**2)
    v[up] = s - np.sin(TWO_PI * s) / TWO_PI
    a[up] = (1 - np.cos(TWO_PI * s)) / r

    flat = (tau >= r) & (tau < r + h)
    p[flat] = r / 2 + (tau[flat] - r)
    v[flat] = 1.0

    down = (tau >= r + h) & (tau < 2 * r + h)
    s = (tau[down] - r - h) / r
    p[down] = r / 2 + h + r * (s - s * s / 2 - (np.cos(TWO_PI * s) - 1) / TWO_PI**2)
    v[down] = 1 - (s - np.sin(TWO_PI * s) / TWO_PI)
    a[down] = -(1 - np.cos(TWO_PI * s)) / r

    back = (tau >= 2 * r + h) & (tau < 2 * r + h + recover)
    s = (tau[back] - 2 * r - h) / recover
    p[back] = shift * (1 - (s - np.sin(TWO_PI * s) / TWO_PI))
    v[back] = -shift / recover * (1 - np.cos(TWO_PI * s))
    a[back] = -TWO_PI * shift / recover**2 * np.sin(TWO_PI * s)
    return p, v, a


def apply_impacts(
    config: ImpactConfig,
    schedule: ImpactSchedule,
    t: np.ndarray,
    pose: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Add platform pulses to pose/vel/acc in place; return the `impact` flags and `push` (N, 3)."""
    n = t.size
    impact = np.zeros(n, dtype=np.int8)
    push = np.zeros((n, 3))
    if schedule.times.size == 0:
        return impact, push
    k = np.searchsorted(schedule.times, t, side="right") - 1  # latest impact started at t
    has = k >= 0
    tau = np.where(has, t - schedule.times[np.maximum(k, 0)], -1.0)
    impact[(tau >= 0) & (tau < config.active_duration)] = 1

    if config.kind == "push":
        on = impact.astype(bool)
        ang = schedule.heading[k[on]]
        push[on, 0] = config.push_force * np.cos(ang)
        push[on, 1] = config.push_force * np.sin(ang)
        return impact, push

    busy = np.flatnonzero((tau >= 0) & (tau < config.busy_duration))
    p, v, a = unit_pulse(tau[busy], config.ramp, config.hold, config.recover)
    scale = config.rate_step * schedule.sign[k[busy]]
    cols = schedule.axis[k[busy]]
    pose[busy, cols] += scale * p
    vel[busy, cols] += scale * v
    acc[busy, cols] += scale * a
    return impact, push
