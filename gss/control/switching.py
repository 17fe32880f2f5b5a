"""A data-generation controller that switches between Table 5 controllers and levels at random.

Values learned from whole episodes of one controller are valid only where that controller went
(docs/design.md#training-data); switching inside episodes gives the learner transitions where one
controller takes over from another's state. The switch times and choices come from the episode's
controller generator, so an episode is reproducible from its seed.

Optional pool ("switch?pool=TC+TE+TB"): switch only among these families or controllers (those
of them that apply to the motion). Random switching among every family puts a single-leg episode
in a foot family that cannot hold one leg within a second or two, so most such episodes fall and
the values learn mostly from falls (docs/design.md#training-data).

Optional dither ("switch?dither=0.1"): small white noise on the targets q of the selected
actions, so that θ̈ also varies in directions the controllers' own feedback never takes. Without
it the joint mapping is poorly identifiable from the data: θ̈ is computed to cancel the state-
dependent offsets, so it is correlated with what the local fits cannot see. Measured on Table 9
row 2 (12 switching episodes per motion, 10 s, map_features 3), median cosine of learned to
analytic rows on held-out episodes: 0.57 / 0.48 / 0.46 (double / single / stepping) without
dither, 0.97 / 0.96 / 0.95 with 0.1 (falls 26 of 36 episodes, against 27 without); 0.3 felled
32 of 36. On `sim-tilt`, where nearly every episode falls within 3 s, 60 and 180 dithered
episodes gave 0.87 / 0.85 / 0.86 and 0.74 / 0.72 / 0.86, against 0.82 / 0.75 / 0.74 for the
embedded model's 636 undithered ones: better, not reliably, and short of 0.98 there.
"""

from __future__ import annotations

import numpy as np

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES, FAMILIES, SWITCH, applies, parse_controller
from gss.control.actions import COM, FORCE, JOINT, MOMENT, N_ACTIONS, SWING, TORSO, ZMP
from gss.control.controllers import BalanceController
from gss.control.targets import MotionTargets
from robot_io.kinematics import RobotKinematics

MEAN_HOLD_S = 1.0  # mean time between switches
MIN_HOLD_S = 0.25  # shortest stretch of one controller

# Dither of 1.0 in each action's own unit: m/s² or rad/s² (torso, swing, CoM), N (force, about
# the robot's weight × 0.1 g), N·m (moment) and m (ZMP); single-joint actions are never dithered.
DITHER_SCALE = np.zeros(N_ACTIONS)
DITHER_SCALE[np.concatenate([TORSO, SWING, COM])] = 1.0
DITHER_SCALE[FORCE], DITHER_SCALE[MOMENT], DITHER_SCALE[ZMP] = 30.0, 3.0, 0.01
assert not DITHER_SCALE[JOINT].any()


def check_dither(dither: float) -> float:
    """The dither as a float, or a ValueError naming what is wrong with it."""
    if not (np.isfinite(dither) and dither >= 0):
        raise ValueError(f"dither must be a finite number ≥ 0, got {dither}")
    return float(dither)


def check_pool(pool: str) -> tuple[str, ...]:
    """'TC+TE+TB1' → ('TC1', 'TC2', 'TC3', 'TE1', …, 'TB1'): families stand for their three
    levels; a ValueError names an entry that is neither a Table 5 family nor a controller."""
    names: list[str] = []
    for entry in pool.split("+"):
        if entry in FAMILIES:
            names += [c for c in CONTROLLER_NAMES if parse_controller(c)[0] == entry]
        elif entry in CONTROLLER_NAMES:
            names.append(entry)
        else:
            raise ValueError(
                f"pool entry {entry!r} is neither a Table 5 family ({', '.join(FAMILIES)}) "
                "nor one of their controllers (TC1 … FB3)"
            )
    return tuple(c for c in CONTROLLER_NAMES if c in names)  # Table 5's order, no repeats


def parse_switch(name: str) -> dict:
    """'switch', 'switch?dither=0.1' or 'switch?pool=TC+TB&dither=0.1' → the
    SwitchingController's options."""
    base, _, query = name.partition("?")
    if base != SWITCH:
        raise ValueError(f"not a switching controller: {name!r}")
    options: dict = {}
    for item in filter(None, query.split("&")):
        key, _, value = item.partition("=")
        if key == "pool":
            options["pool"] = check_pool(value)
        elif key == "dither":
            try:
                options["dither"] = float(value)  # its range is checked by SwitchingController
            except ValueError:
                raise ValueError(f"dither must be a number, got {value!r} in {name!r}") from None
        else:
            raise ValueError(f"unknown option {key!r} in {name!r} (dither, pool)")
    return options


def switch_candidates(motion_stance: str, pool: tuple[str, ...] | None = None) -> list[str]:
    """The Table 5 controllers (of the pool, if given) that apply to a motion (foot families
    need a swing foot); a ValueError if none of the pool does."""
    names = [c for c in CONTROLLER_NAMES if applies(c, motion_stance)]
    if pool is None:
        return names
    chosen = [c for c in names if c in pool]
    if not chosen:
        raise ValueError(f"no controller of the pool {'+'.join(pool)} applies to {motion_stance}")
    return chosen


class SwitchingController(BalanceController):
    """One balance controller whose family and level change at random times (bumpless)."""

    def __init__(
        self,
        motion_name: str,
        kin: RobotKinematics | None = None,
        motion: MotionTargets | None = None,
        dt: float = CONTROL_DT,
        mean_hold: float = MEAN_HOLD_S,
        min_hold: float = MIN_HOLD_S,
        dither: float = 0.0,
        pool: tuple[str, ...] | None = None,
    ) -> None:
        if not (mean_hold > 0 and 0 < min_hold <= mean_hold):
            raise ValueError("need 0 < min_hold <= mean_hold")
        self.dither = check_dither(dither)
        self._dither_rng: np.random.Generator | None = None
        self.candidates = switch_candidates(motion_name, pool)
        self.mean_hold, self.min_hold = mean_hold, min_hold
        self._rng = np.random.default_rng(0)
        self._next_switch = 0
        super().__init__(self.candidates[0], kin, motion, dt)
        self.name = "switch"
        self.history: list[tuple[int, str]] = []

    def reset(self, rng: np.random.Generator | None = None) -> None:
        super().reset(rng)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.history = []
        # its own stream, drawn only when dithering: undithered episodes keep their switch times
        if self.dither > 0:
            self._dither_rng = np.random.default_rng(int(self._rng.integers(2**63)))
        self._pick()

    def _pick(self) -> None:
        choice = self.candidates[int(self._rng.integers(len(self.candidates)))]
        self.switch(choice)
        self.name = "switch"
        self.history.append((self.tick, choice))
        hold = self.min_hold + self._rng.exponential(self.mean_hold - self.min_hold)
        self._next_switch = self.tick + max(1, int(round(hold / self.dt)))

    def command(
        self,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        x: np.ndarray | None = None,
        loads: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.tick >= self._next_switch:
            self._pick()
        return super().command(platform_pose, platform_vel, platform_acc, x, loads)

    def apply(
        self,
        base: np.ndarray,
        levels: np.ndarray,
        q: np.ndarray,
        b: np.ndarray,
        offset: np.ndarray,
    ) -> None:
        if self.dither > 0 and self._dither_rng is not None:
            noise = np.zeros(N_ACTIONS)
            noise[base] = (
                self.dither * DITHER_SCALE[base] * self._dither_rng.standard_normal(len(base))
            )
            q = q + noise  # recorded as the target the control law realised
        super().apply(base, levels, q, b, offset)
