"""Gains of the adjustment formulas (Table 6) — the one place they live.

Interpretation (docs/design.md#gains): Table 6 prints the torso, swing-foot and CoM pairs as
(K21, K22) = (14.1, 100), (20, 100), (28.2, 100). Read as (position, velocity) gains those loops
would be overdamped tenfold; they only make sense as (damping, stiffness): stiffness 100 s⁻² is
ω = 10 rad/s and 14.1 / 20 / 28.2 are 2ζω for ζ = 0.707, 1.0, 1.41. So Kp = 100 s⁻² and
Kd = 14.1 / 20 / 28.2 s⁻¹ at levels 1 / 2 / 3.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class LevelGains:
    """One parameter level of every adjustment formula (Eq. 1–7)."""

    level: int
    k_joint: tuple[float, float, float]  # K11, K12, K13 (Eq. 1–2)
    eps_joint: tuple[float, float, float]  # ε1 (rad), ε2 (rad/s), ε3 (rad/s²)
    kp: float  # stiffness of torso, swing-foot and CoM PD (Eq. 3–5), s⁻²
    kd: float  # damping of the same, s⁻¹
    k51: float  # energy attenuation of the CoM velocity (Eq. 6), s⁻¹
    k52: float  # energy attenuation of the angular momentum (Eq. 6), s⁻¹
    k6: float  # capture-point gain of the ZMP action (Eq. 7)

    @cached_property
    def joint_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """K1j and εj (36,) for position, velocity and acceleration end to end, as
        JointLimits.stacked lays out the bounds (Eq. 2 in one call)."""
        return np.repeat(self.k_joint, 12), np.repeat(self.eps_joint, 12)


def _eps(deg: float, deg_s: float, deg_s2: float) -> tuple[float, float, float]:
    return tuple(float(v) for v in np.radians([deg, deg_s, deg_s2]))  # type: ignore[return-value]


LEVELS: dict[int, LevelGains] = {
    1: LevelGains(1, (5.0, 3.0, 1.0), _eps(4, 6, 12), 100.0, 14.1, 1.0, 0.5, 0.8),
    2: LevelGains(2, (4.0, 2.0, 1.0), _eps(7, 10, 20), 100.0, 20.0, 1.5, 0.8, 1.2),
    3: LevelGains(3, (3.0, 1.0, 1.0), _eps(10, 15, 30), 100.0, 28.2, 2.0, 1.0, 1.6),
}


def gains(level: int) -> LevelGains:
    try:
        return LEVELS[level]
    except KeyError:
        raise ValueError(f"parameter level must be 1, 2 or 3, got {level!r}") from None
