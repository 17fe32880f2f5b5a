"""Swing-foot trajectories: lift-off to touchdown with zero velocity and acceleration at both ends.

The foot glides from its lift-off pose to its landing pose on a quintic time scaling
(10s³ − 15s⁴ + 6s⁵) in x, y, z and the three Euler angles, and rises on top of that by a bump
64 h s³(1 − s)³ whose peak is the step height h at mid-swing. Both shapes have zero first and
second derivatives at s = 0 and s = 1, so the sole's velocity and acceleration are continuous
through lift-off and touchdown (the stance phases on either side are at rest), and the foot
lands exactly on its target. Everything is vectorised over the sample times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_STEP_HEIGHT = 0.04  # m


def quintic(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest scaling σ(s) and its first two derivatives in s, for s clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    s2 = s * s
    return (
        s2 * s * (10 - 15 * s + 6 * s2),
        30 * s2 * (1 - s) ** 2,
        60 * s * (1 - s) * (1 - 2 * s),
    )


def bump(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """64 s³(1 − s)³ (peak 1 at s = ½) and its first two derivatives in s, zero outside [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    u = 1 - s
    return (
        64 * s**3 * u**3,
        192 * s**2 * u**2 * (u - s),
        384 * s * u * (u * u - 3 * s * u + s * s),
    )


@dataclass(frozen=True)
class SwingTrajectory:
    """One swing: poses are [x, y, z, θ1, θ2, θ3] (Euler 3-2-1) in the platform frame."""

    start: np.ndarray  # (6,) lift-off pose
    end: np.ndarray  # (6,) landing pose
    t_lift: float  # s
    duration: float  # s
    height: float = DEFAULT_STEP_HEIGHT  # m, clearance above the straight line at mid-swing

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f"swing duration must be positive, got {self.duration}")
        object.__setattr__(self, "start", np.asarray(self.start, float).copy())
        object.__setattr__(self, "end", np.asarray(self.end, float).copy())

    @property
    def t_land(self) -> float:
        return self.t_lift + self.duration

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose, rate and acceleration (N, 6) at times t (N,); at rest outside the swing."""
        t = np.atleast_1d(np.asarray(t, float))
        s = (t - self.t_lift) / self.duration
        inside = ((s > 0) & (s < 1))[:, None]
        sig, dsig, ddsig = quintic(s)
        z, dz, ddz = bump(s)
        delta = self.end - self.start
        lift = np.array([0, 0, self.height, 0, 0, 0])
        T = self.duration
        pose = self.start + sig[:, None] * delta + z[:, None] * lift
        vel = (dsig[:, None] * delta + dz[:, None] * lift) / T
        acc = (ddsig[:, None] * delta + ddz[:, None] * lift) / T**2
        return pose, np.where(inside, vel, 0.0), np.where(inside, acc, 0.0)
