"""The known answer of an alternating platform, as a controller: a Table 5 controller per regime.

`regime?jolt-z=TC1&shake-xy=TE1` (the default for `regime`) runs TC1 while the platform moves
along jolt-z's axes and TE1 while it moves along shake-xy's, from the published platform state
alone: the regime is the one whose axes move at this tick, and while nothing moves the last one
holds (the first listed before any). On the `known-answer` preset that is the choice the learned
stabilizer should find from the state (docs/design.md#known-answer). Switching is bumpless: the
commanded state carries over, as in the random switching of gss.control.switching.
"""

from __future__ import annotations

import numpy as np

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES, REGIME
from gss.control.controllers import BalanceController
from gss.control.targets import MotionTargets
from platform_sim.presets import get_preset
from robot_io.kinematics import RobotKinematics

DEFAULT_ANSWER = (("jolt-z", "TC1"), ("shake-xy", "TE1"))


def parse_regime(name: str) -> tuple[tuple[str, str], ...]:
    """'regime' or 'regime?jolt-z=TC1&shake-xy=TE1' → ((preset, controller), …), in order.

    Each preset must be a plain one with moving axes, no two sharing an axis, and each
    controller one of Table 5's; a ValueError names what is wrong."""
    base, _, query = name.partition("?")
    if base != REGIME:
        raise ValueError(f"not a regime controller: {name!r}")
    pairs = [item.partition("=")[::2] for item in filter(None, query.split("&"))]
    pairs = pairs or list(DEFAULT_ANSWER)
    axes = []
    for preset, controller in pairs:
        try:
            p = get_preset(preset)
        except ValueError as err:
            raise ValueError(f"{err} (in {name!r})") from None
        if p.regimes or not p.moving_axes.size:
            raise ValueError(f"regime {preset!r} must be a plain preset that moves (in {name!r})")
        if controller not in CONTROLLER_NAMES:
            raise ValueError(
                f"regime {preset!r} needs a Table 5 controller (TC1 … FB3), got {controller!r}"
            )
        axes.append(set(p.moving_axes.tolist()))
    if len(pairs) < 2 or any(a & b for i, a in enumerate(axes) for b in axes[i + 1 :]):
        raise ValueError(f"need two or more regimes moving different axes, got {name!r}")
    return tuple(pairs)


class RegimeController(BalanceController):
    """Runs the controller of the regime whose platform axes move (see the module docstring)."""

    def __init__(
        self,
        answer: tuple[tuple[str, str], ...] = DEFAULT_ANSWER,
        kin: RobotKinematics | None = None,
        motion: MotionTargets | None = None,
        dt: float = CONTROL_DT,
    ) -> None:
        self.answer = answer
        # (regimes, 6) True where a regime's preset moves that platform axis
        self._axes = np.array([get_preset(p).amplitude > 0 for p, _ in answer])
        super().__init__(answer[0][1], kin, motion, dt)
        self.name = REGIME

    def reset(self, rng: np.random.Generator | None = None) -> None:
        super().reset(rng)
        self.switch(self.answer[0][1])
        self.name = REGIME

    def regime(self, platform_vel: np.ndarray) -> int | None:
        """The index of the regime whose axes move now (None: the platform is at rest)."""
        moving = (self._axes & (np.asarray(platform_vel) != 0)).any(axis=1)
        return int(np.argmax(moving)) if moving.any() else None

    def command(
        self,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        x: np.ndarray | None = None,
        loads: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        now = self.regime(platform_vel)
        if now is not None and self.answer[now][1] != self.current_controller:
            self.switch(self.answer[now][1])
            self.name = REGIME
        return super().command(platform_pose, platform_vel, platform_acc, x, loads)

    @property
    def current_controller(self) -> str:
        """The Table 5 controller running now."""
        return f"{self.family}{self.level}"
