"""Amplitude, velocity and acceleration limits of the training platform (docs/design.md#platform).

Axes are ordered like the pose X_P = [x, y, z, θ1, θ2, θ3] (metres, radians). Limits are
symmetric (±) and apply per axis to the pose coordinate and its time derivatives; for the angles
that is the Euler-angle rate, which is how the platform's actuators are specified in the paper.
An axis whose amplitude is 0 does not move at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

ROLL, PITCH = 3, 4


def _frozen_vector(value: Any, name: str) -> np.ndarray:
    vec = np.array(value, dtype=np.float64)  # always a private copy
    if vec.shape != (6,):
        raise ValueError(f"{name} must have 6 entries (x, y, z, roll, pitch, yaw), got {vec.shape}")
    if not np.all(np.isfinite(vec)) or np.any(vec < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {vec}")
    vec.setflags(write=False)
    return vec


@dataclass(frozen=True, eq=False)
class PlatformPreset:
    """Per-axis limits of the random platform motion, SI units (m, rad, s).

    `speed_fraction` is the range from which each move draws the fraction of the velocity and
    acceleration limits it may use, so that moves differ in speed and not all hit the limits.
    """

    name: str
    description: str
    amplitude: np.ndarray
    max_vel: np.ndarray
    max_acc: np.ndarray
    dwell: tuple[float, float] = (0.0, 1.0)
    speed_fraction: tuple[float, float] = field(default=(0.4, 1.0))
    # An alternating preset (`alternating`): the platform moves by one of these presets at a time,
    # for a stretch of regime_s seconds each (drawn uniformly), in turn from a random first one.
    regimes: tuple[PlatformPreset, ...] = ()
    regime_s: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for key in ("amplitude", "max_vel", "max_acc"):
            object.__setattr__(self, key, _frozen_vector(getattr(self, key), key))
        moving = self.amplitude > 0
        if np.any(moving & ((self.max_vel <= 0) | (self.max_acc <= 0))):
            raise ValueError(
                f"preset {self.name!r}: a moving axis needs max_vel > 0 and max_acc > 0"
            )
        lo, hi = (float(v) for v in self.dwell)
        if not (0.0 <= lo <= hi and np.isfinite(hi)):
            raise ValueError(f"preset {self.name!r}: dwell must be 0 <= lo <= hi, got {self.dwell}")
        object.__setattr__(self, "dwell", (lo, hi))
        flo, fhi = (float(v) for v in self.speed_fraction)
        if not (0.0 < flo <= fhi <= 1.0):
            raise ValueError(
                f"preset {self.name!r}: speed_fraction must be 0 < lo <= hi <= 1, "
                f"got {self.speed_fraction}"
            )
        object.__setattr__(self, "speed_fraction", (flo, fhi))
        if self.regimes:
            rlo, rhi = (float(v) for v in self.regime_s)
            if len(self.regimes) < 2 or any(r.regimes for r in self.regimes):
                raise ValueError(
                    f"preset {self.name!r}: alternate between two or more plain presets"
                )
            if not (0.0 < rlo <= rhi and np.isfinite(rhi)):
                raise ValueError(
                    f"preset {self.name!r}: regime_s must be 0 < lo <= hi, got {self.regime_s}"
                )
            object.__setattr__(self, "regimes", tuple(self.regimes))
            object.__setattr__(self, "regime_s", (rlo, rhi))

    @property
    def moving_axes(self) -> np.ndarray:
        """Indices of the axes with a non-zero amplitude."""
        return np.flatnonzero(self.amplitude > 0)

    @classmethod
    def tilt(
        cls,
        name: str,
        description: str,
        amplitude_deg: float,
        max_vel_deg: float,
        max_acc_deg: float,
        dwell: tuple[float, float] = (0.0, 1.0),
        axes: tuple[int, ...] = (ROLL, PITCH),
    ) -> PlatformPreset:
        """A preset that tilts the given angle axes (default roll and pitch), limits in degrees."""
        amp, vel, acc = np.zeros(6), np.zeros(6), np.zeros(6)
        idx = list(axes)
        if any(i not in (3, 4, 5) for i in idx):
            raise ValueError(f"tilt axes must be angle axes 3..5, got {axes}")
        amp[idx] = np.deg2rad(amplitude_deg)
        vel[idx] = np.deg2rad(max_vel_deg)
        acc[idx] = np.deg2rad(max_acc_deg)
        return cls(name, description, amp, vel, acc, dwell)

    @classmethod
    def alternating(
        cls,
        name: str,
        description: str,
        regimes: tuple[PlatformPreset, ...],
        regime_s: tuple[float, float],
    ) -> PlatformPreset:
        """Stretches of one regime at a time; its limits are the largest of the regimes', the
        bounds a device or a clamp must allow."""

        def most(key: str) -> np.ndarray:
            return np.max([getattr(r, key) for r in regimes], axis=0)

        return cls(
            name,
            description,
            most("amplitude"),
            most("max_vel"),
            most("max_acc"),
            regimes=regimes,
            regime_s=regime_s,
        )

    def as_dict(self) -> dict[str, Any]:
        """Plain-Python form, for recording properties and TOML-like configs."""
        return {
            "name": self.name,
            "description": self.description,
            "amplitude": self.amplitude.tolist(),
            "max_vel": self.max_vel.tolist(),
            "max_acc": self.max_acc.tolist(),
            "dwell": list(self.dwell),
            "speed_fraction": list(self.speed_fraction),
            **(
                {"regimes": [r.name for r in self.regimes], "regime_s": list(self.regime_s)}
                if self.regimes
                else {}
            ),
        }


def _table9(row: int, amp: float, vel: float, acc: float) -> PlatformPreset:
    return PlatformPreset.tilt(
        f"table9-row{row}",
        f"Table 9 row {row}: roll and pitch ±{amp:g}°, ±{vel:g}°/s, ±{acc:g}°/s² "
        "(2-DOF experiment platform).",
        amp,
        vel,
        acc,
    )


def _translation(
    name: str, description: str, axes: list[int], amp: float, vel: float, acc: float
) -> PlatformPreset:
    """A preset moving the given translation axes (m, m/s, m/s²), with dwells of 0–0.5 s."""
    limits = np.zeros((3, 6))
    limits[:, axes] = np.array([[amp], [vel], [acc]])
    return PlatformPreset(name, description, *limits, (0.0, 0.5))


# The two regimes of the learner's known-answer benchmark (docs/design.md#known-answer): on one
# leg, energy attenuation (TE) holds horizontal shaking and the CoM controllers (TC) do not;
# vertical jolts the other way round.
SHAKE_XY = _translation(
    "shake-xy",
    "Horizontal shaking: x and y ±3 cm, ±0.2 m/s, ±2 m/s², dwells of 0–0.5 s; no tilt.",
    [0, 1],
    0.03,
    0.2,
    2.0,
)
JOLT_Z = _translation(
    "jolt-z",
    "Vertical jolts: z ±4 cm, ±0.4 m/s, ±6 m/s², dwells of 0–0.5 s; no tilt.",
    [2],
    0.04,
    0.4,
    6.0,
)

PRESETS: dict[str, PlatformPreset] = {
    p.name: p
    for p in (
        PlatformPreset(
            "static",
            "Platform at rest (no motion).",
            np.zeros(6),
            np.zeros(6),
            np.zeros(6),
            (0.0, 0.0),
        ),
        PlatformPreset.tilt(
            "sim-tilt",
            "Section 5.1 simulation protocol: sagittal and lateral tilt ±25°. The paper gives no "
            "rate limits; ±30°/s and ±60°/s² are our choice.",
            25.0,
            30.0,
            60.0,
        ),
        SHAKE_XY,
        JOLT_Z,
        PlatformPreset.alternating(
            "known-answer",
            "The learner's known-answer benchmark: jolt-z's vertical jolts and shake-xy's "
            "horizontal shaking in turn, 4–6 s each, from a random first regime.",
            (JOLT_Z, SHAKE_XY),
            (4.0, 6.0),
        ),
        PlatformPreset.tilt(
            "platform-2dof",
            "Section 4.2 2-DOF experiment platform: roll and pitch ±20°, ±40°/s, ±60°/s².",
            20.0,
            40.0,
            60.0,
        ),
        _table9(1, 7, 10, 20),
        _table9(2, 14, 15, 30),
        _table9(3, 20, 20, 40),
        _table9(4, 20, 25, 60),
    )
}


# The 2-DOF experiment platform's own limits: the serial host and the emulator clamp to them.
DEVICE_PRESET = "platform-2dof"


def get_preset(name: str) -> PlatformPreset:
    """Look a preset up by name; the error lists the valid names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"unknown platform preset {name!r}; valid presets: {', '.join(PRESETS)}"
        ) from None
