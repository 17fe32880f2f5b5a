"""Filtered first and second derivatives of many channels at once.

Joint angles, torso and foot poses and flip angles are measured (or estimated) as positions only;
their rates and accelerations come from one critically damped g-h-k (fading-memory, constant
acceleration) filter run on all channels as numpy arrays, so one tick costs a handful of vector
operations whatever the channel count. The g-h-k filter tracks a quadratic without steady-state
lag, which a first-order low-pass on finite differences does not.
"""

from __future__ import annotations

import numpy as np
from filterpy.gh import GHKFilter, critical_damping_parameters


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles mapped to [-π, π)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


class Differentiator:
    """Vectorised g-h-k tracker: positions in, (positions, rates, accelerations) out.

    `theta` (scalar or per channel, 0 < θ < 1) is the fading-memory factor: the weight of a
    sample decays by θ per tick, so the memory is about 1/(1 − θ) ticks; small θ follows fast
    motion, large θ rejects noise. Channels flagged `angular` are unwrapped against the
    prediction, so a ±π wrap of an Euler angle is not seen as a jump. A non-finite measurement
    leaves its channel coasting on the prediction.
    """

    def __init__(
        self,
        n_channels: int,
        dt: float,
        theta: float | np.ndarray,
        angular: np.ndarray | None = None,
    ) -> None:
        theta = np.broadcast_to(np.asarray(theta, float), (n_channels,))
        if np.any((theta <= 0) | (theta >= 1)):
            raise ValueError("theta must lie in (0, 1) for every channel")
        gains = np.array([critical_damping_parameters(float(t), order=3) for t in theta])
        self.n = n_channels
        self.dt = float(dt)
        self.angular = (
            np.zeros(n_channels, bool) if angular is None else np.asarray(angular, bool).copy()
        )
        self._ang = np.flatnonzero(self.angular)
        z = np.zeros(n_channels)
        self._f = GHKFilter(z.copy(), z.copy(), z.copy(), self.dt, *gains.T)

    def reset(
        self,
        position: np.ndarray,
        rate: np.ndarray | None = None,
        acceleration: np.ndarray | None = None,
    ) -> None:
        """Start from a known state (rates and accelerations default to zero)."""
        f = self._f
        f.x = np.array(position, float)
        f.dx = np.zeros(self.n) if rate is None else np.array(rate, float)
        f.ddx = np.zeros(self.n) if acceleration is None else np.array(acceleration, float)

    def shift(self, delta: np.ndarray) -> None:
        """Move the tracked positions by `delta` (a change of frame), keeping the derivatives."""
        self._f.x = self._f.x + delta

    def update(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One tick: returns the filtered positions, rates and accelerations (arrays owned here)."""
        f, dt = self._f, self.dt
        z = np.asarray(z, float)
        a = self._ang
        # Common path: all finite and no angle anywhere near a ±π wrap since the last tick.
        if not np.isfinite(z).all() or (a.size and np.abs(z[a] - f.x[a]).max() > 3.0):
            pred = f.x + dt * f.dx + (0.5 * dt * dt) * f.ddx
            z = np.where(np.isfinite(z), z, pred)
            z[a] = pred[a] + wrap_angle(z[a] - pred[a])
        f.update(z)
        return f.x, f.dx, f.ddx

    @property
    def position(self) -> np.ndarray:
        return self._f.x

    @property
    def rate(self) -> np.ndarray:
        return self._f.dx

    @property
    def acceleration(self) -> np.ndarray:
        return self._f.ddx
