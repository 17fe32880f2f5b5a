"""The 18 model-based balance controllers of Table 5 (TC, FC, TE, FE, TB, FB × levels 1–3).

Each controller is a fixed action selection A (Table 5) with the formulas at one parameter
level, run through the control law every 5 ms tick. The joint accelerations are integrated into
position and velocity commands for the servos. Every tick leaves the data of the transition
⟨x, I, θ̈, r, x'⟩ (I: which formula of which action was active) in `last`.

Which motions each family applies to: the torso families (TC, TE, TB) apply to every motion; the
foot families (FC, FE, FB) act through a swing foot, so they apply to single-leg stance and
stepping only (in stepping's double-support phases they use their torso counterpart).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from gss.catalog import CONTROL_DT, FAMILIES, FIXED, FOOT_FAMILIES, parse_controller
from gss.control.actions import (
    COM,
    FORCE,
    MOMENT,
    N_ACTIONS,
    SWING,
    SWING_ROT,
    TORSO,
    TORSO_ROT,
    ZMP,
)
from gss.control.adjustments import JointLimits, Target, adjustments
from gss.control.control_law import joints_near_limits, replace_for_limits, solve
from gss.control.gains import LevelGains, gains
from gss.control.gating import ContactGate, GateState, contact_gate
from gss.control.handback import SwingHandback
from gss.control.targets import MotionTargets, anchored_swing, motion_targets
from gss.control.task_model import PlatformKinematics, TaskModel, TaskState
from robot_io.kinematics import RobotKinematics
from robot_io.robot_model import JOINT_NAMES

_SELECTIONS: dict[str, np.ndarray] = {
    "track": np.concatenate([TORSO, SWING]),
    "TC": np.concatenate([COM, TORSO_ROT, SWING]),
    # FC keeps the swing foot's height: the CoM moves along the platform with the swing foot's
    # x and y, and its height row would take the foot's height off its anchor (docs/design.md#fc).
    "FC": np.concatenate([TORSO, COM[:2], SWING[2:3], SWING_ROT]),
    "TE": np.concatenate([FORCE, MOMENT, SWING]),
    "FE": np.concatenate([TORSO, FORCE, MOMENT]),
    "TB": np.concatenate([ZMP, TORSO[2:3], TORSO_ROT, SWING]),
    "FB": np.concatenate([TORSO, ZMP, SWING[2:3], SWING_ROT]),
}
TORSO_COUNTERPART = {"FC": "TC", "FE": "TE", "FB": "TB"}  # where a foot family cannot act
# Before a planned touchdown a foot family hands the swing foot back to its plan (it acts as its
# torso counterpart, as in double support) so the foot lands where the step was planned; the
# hand-back is blended (gss.control.handback). FE leaves all six swing rows free and carries F
# and M with the swing leg alone (AB condition ~6e4 in single stance, so the damped solve): its
# foot drifts ~6 cm and 10° in 0.35 s of a 0.8 s swing, and with a 0.4 s or 0.55 s guard it fell
# on the static platform within 10 s; with 0.7 s FE1–3 keep stepping for 20 s (measured).
LANDING_GUARD_S = {"FC": 0.4, "FE": 0.7, "FB": 0.4}


def swing_free(family: str, target: Target) -> bool:
    """Whether a foot family may balance with the swing foot at this target: single support
    with more than its landing guard left before the next planned touchdown."""
    return len(target.stance) == 1 and target.touchdown_in > LANDING_GUARD_S[family]


def acting_family(family: str, families: tuple[str, ...]) -> str | None:
    """The family that acts for `family` where only `families` may (`usable_families`): itself,
    or a foot family's torso counterpart where it has no free swing foot, as the Table 5
    controllers do; None where neither may."""
    if family in families:
        return family
    torso = TORSO_COUNTERPART.get(family)
    return torso if torso in families else None


def usable_families(target: Target) -> tuple[str, ...]:
    """The families that may act at this target (a foot family needs a free swing foot)."""
    return tuple(f for f in FAMILIES if f not in FOOT_FAMILIES or swing_free(f, target))


def selection(family: str) -> np.ndarray:
    """The 12 action indices a family selects (Table 5)."""
    try:
        return _SELECTIONS[family]
    except KeyError:
        raise ValueError(f"unknown controller family {family!r}") from None


_POSITION_ROW = np.zeros(N_ACTIONS, dtype=bool)
_POSITION_ROW[np.concatenate([TORSO[:3], COM, ZMP])] = True


def holds_position(selected: np.ndarray) -> bool:
    """Whether a selection holds the body's position on the platform (torso or CoM position, or
    the ZMP); TE's forces and moments do not, and its swing foot rides with the body."""
    return bool(_POSITION_ROW[selected].any())  # (a mask: np.isin cost 26 µs a tick)


def swing_rows_tracked(selected: np.ndarray) -> np.ndarray:
    """(6,) bool: which swing-foot rows a selection of actions tracks."""
    mask = np.zeros(N_ACTIONS, dtype=bool)
    mask[selected] = True
    return mask[SWING]


def swing_placement(selected: np.ndarray, tracked: np.ndarray) -> str:
    """Where along the platform a selection's swing-foot target sits (`anchored_swing`):
    where the foot is when its x and y are left to balance rows (FC, FB), carried with the
    torso when nothing holds the body's position (TE), where the plan puts it otherwise."""
    if not tracked[:2].all():
        return "foot"
    return "plan" if holds_position(selected) else "torso"


def tracking_prior(target: Target, chosen: np.ndarray) -> np.ndarray | None:
    """The selection a rejected (badly conditioned) solve falls back on in the directions it
    cannot act in: the plain tracking selection, for a single-support selection that holds no
    swing-foot row (FE: its six swing-leg rows, F and M, are nearly dependent, AB ~1e5, and a
    damped solve towards zero acceleration let the free foot drift and the sole rock;
    docs/design.md#control-law). None: the damped solve as it is."""
    if len(target.stance) != 1 or swing_rows_tracked(chosen).any():
        return None
    return _SELECTIONS["track"]


@dataclass
class TickRecord:
    """What one tick of a controller did: the transition's I and θ̈, and diagnostics."""

    active: np.ndarray = field(default_factory=lambda: np.zeros(N_ACTIONS))  # 0/1 per action
    level: np.ndarray = field(default_factory=lambda: np.zeros(N_ACTIONS))  # formula level
    ddtheta: np.ndarray = field(default_factory=lambda: np.zeros(12))
    q: np.ndarray = field(default_factory=lambda: np.zeros(N_ACTIONS))
    cond: float = 1.0
    rejected: bool = False
    limit_swaps: int = 0


@dataclass
class CommandedState:
    """A balance controller's state between ticks: its commanded posture, rates and blends."""

    theta: np.ndarray
    dtheta: np.ndarray
    ddtheta: np.ndarray
    tick: int
    com_height: float
    handback: SwingHandback
    gate: GateState


class GatedMotionClock:
    """A controller's own clock over its motion (`motion`, its contact `gate`, the motion
    `tick`): what the next command acts on."""

    motion: MotionTargets
    gate: ContactGate
    tick: int

    _cached: tuple[int, int | None, Target] | None = None

    def current_target(self) -> Target:
        """The target this tick's command acts on: the motion tick's, after contact gating.

        A tick asks for it more than once (the estimator's stance, the command), so the last
        one is kept; targets are never modified in place."""
        landed = self.gate.landing(self.tick)
        c = self._cached
        if c is None or c[0] != self.tick or c[1] != landed:
            c = self._cached = (self.tick, landed, self.motion.target(self.tick, landed=landed))
        return c[2]

    @property
    def stance(self) -> tuple[str, ...]:
        """The stance this tick's command acts in: the motion tick's, after contact gating."""
        return self.current_target().stance

    def stance_age(self) -> float:
        """Seconds the plan has been in the contact phase of the motion tick, on this
        controller's own clock (the stance does not age while the gate holds a lift-off back):
        where in its gait cycle the robot is."""
        k = min(max(self.tick, 0), self.motion.n - 1)
        return float(k - self.motion.phase_start[k]) * self.motion.motion.dt


class BalanceController(GatedMotionClock):
    """One of the Table 5 controllers (or the plain tracking selection) at one level."""

    def __init__(
        self,
        name: str,
        kin: RobotKinematics | None = None,
        motion: MotionTargets | None = None,
        dt: float = CONTROL_DT,
    ) -> None:
        self.name = name
        self.family, self.level = parse_controller(name)
        if self.family == FIXED:
            raise ValueError("use FixedPosture for the 'fixed' controller")
        self.kin = kin or RobotKinematics.default()
        p = self.kin.params
        self.limits = JointLimits(p.lower, p.upper, p.max_velocity, p.max_acceleration)
        self.gains = gains(self.level)
        self.model = TaskModel(self.kin)
        self.motion = motion or motion_targets("double")
        self.dt = dt
        self.g = p.gravity
        self.last = TickRecord()
        self.handback = SwingHandback(dt)
        self.gate = contact_gate(self.motion, p)
        self.loads: np.ndarray | None = None
        self.last_x: np.ndarray | None = None
        self.reset()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        self.handback.reset()
        self.gate.reset()
        target = self.motion.target(0)
        self.theta = np.array(target.theta, dtype=float)
        self.dtheta = np.zeros(12)
        self.ddtheta = np.zeros(12)
        self.tick = 0
        # l_C: the CoM's distance from the support centre in the nominal posture.
        state = self.model.update(
            self.theta,
            self.dtheta,
            target.stance,
            pin.SE3(target.ref_sole_rot, target.ref_sole_pos),
            PlatformKinematics.at_rest(self.g),
        )
        self.com_height = float(np.linalg.norm(state.com - target.support_centre))

    def switch(self, name: str) -> None:
        """Continue the episode as another Table 5 controller (family and level), mid-motion.

        The commanded posture and rates carry over, so the switch is bumpless; data generation
        uses it to give switched behaviour support (docs/design.md#training-data).
        """
        family, level = parse_controller(name)
        if family == FIXED:
            raise ValueError("cannot switch to the fixed posture")
        self.name, self.family, self.level = name, family, level
        self.gains = gains(level)

    def commanded_state(self) -> CommandedState:
        """What a controller carries from tick to tick (copies), for `take_over`."""
        return CommandedState(
            self.theta.copy(),
            self.dtheta.copy(),
            self.ddtheta.copy(),
            self.tick,
            self.com_height,
            copy.deepcopy(self.handback),
            copy.deepcopy(self.gate.state),
        )

    def take_over(self, state: CommandedState) -> None:
        """Continue from another controller's commanded state (bumpless, like `switch`).

        Studies branch an episode: several controllers each continue from one saved state
        (`gss check-ranking`). The state is copied, so it can be handed to many.
        """
        self.theta, self.dtheta, self.ddtheta = (
            state.theta.copy(),
            state.dtheta.copy(),
            state.ddtheta.copy(),
        )
        self.tick, self.com_height = state.tick, state.com_height
        self.handback = copy.deepcopy(state.handback)
        self.gate.state = copy.deepcopy(state.gate)

    def command(
        self,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        x: np.ndarray | None = None,
        loads: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control tick: joint position and velocity commands for the servos.

        The model-based controllers act on their own commanded state and the platform's; `x`
        (the estimated system variables) and `loads` (the soles' measured normal forces, L and
        R, N) gate the motion's lift-offs and touchdowns (gss.control.gating).
        """
        self.last_x, self.loads = x, loads
        target, platform, state = self.task_state(platform_pose, platform_vel, platform_acc)
        family = self.family
        if family in FOOT_FAMILIES and not swing_free(family, target):
            family = TORSO_COUNTERPART[family]
        base = selection(family)
        target = self.swing_target(target, state, base)
        q = self.adjust(state, target, platform, self.gains)
        self.apply(base, np.full(N_ACTIONS, self.level), q, state.B, state.offset)
        return self.theta.copy(), self.dtheta.copy()

    def task_state(
        self, platform_pose: np.ndarray, platform_vel: np.ndarray, platform_acc: np.ndarray
    ) -> tuple[Target, PlatformKinematics, TaskState]:
        """This tick's motion target, platform kinematics and task model (B, offsets)."""
        target = self.current_target()
        platform = PlatformKinematics.from_state(platform_pose, platform_vel, platform_acc, self.g)
        state = self.model.update(
            self.theta,
            self.dtheta,
            target.stance,
            pin.SE3(target.ref_sole_rot, target.ref_sole_pos),
            platform,
        )
        self.state = state
        return target, platform, state

    def swing_target(self, target: Target, state: TaskState, selected: np.ndarray) -> Target:
        """The swing foot's plan on the platform, read from the torso as it is, then the
        hand-back blend of rows the selection takes back (docs/motions.md)."""
        tracked = swing_rows_tracked(selected)
        along = swing_placement(selected, tracked)
        anchored = anchored_swing(target, state, target.torso_acc, along)
        return self.handback.target(anchored, state, tracked)

    def adjust(
        self,
        state: TaskState,
        target: Target,
        platform: PlatformKinematics,
        level_gains: LevelGains,
    ) -> np.ndarray:
        """q (35,): every action's formula (Eq. 1–7) at one parameter level."""
        return adjustments(
            state,
            target,
            platform,
            level_gains,
            self.limits,
            self.theta,
            self.dtheta,
            self.ddtheta,
            self.com_height,
        )

    def apply(
        self,
        base: np.ndarray,
        levels: np.ndarray,
        q: np.ndarray,
        b: np.ndarray,
        offset: np.ndarray,
    ) -> None:
        """Joint-limit swaps (Eq. 15), the control law (Eq. 14) and integration; fills `last`.

        levels (35,): the formula level each action would use; q its adjustment at that level.
        """
        near = joints_near_limits(
            self.theta, self.dtheta, self.ddtheta, self.limits.near_thresholds(self.gains.eps_joint)
        )
        chosen = replace_for_limits(base, b, near) if near.any() else base
        sol = solve(b, chosen, q, offset, tracking_prior(self.current_target(), chosen))
        self._integrate(sol.ddtheta)
        rec = self.last
        rec.active = np.zeros(N_ACTIONS)
        rec.active[chosen] = 1.0
        rec.level = rec.active * levels
        rec.ddtheta = self.ddtheta.copy()
        rec.q = q
        rec.cond, rec.rejected = sol.cond, sol.rejected
        # (sets, not np.isin: 12 elements, and isin's overhead was a sixth of a tick)
        rec.limit_swaps = len(set(chosen.tolist()) - set(base.tolist()))
        self.tick = self.gate.advance(self.tick, self.loads, self.last_x)

    def _integrate(self, ddtheta: np.ndarray) -> None:
        lim, dt = self.limits, self.dt
        # (np.minimum/np.maximum: np.clip's arithmetic without its per-call wrapper)
        neg_vmax, neg_amax = lim.negated
        dd = np.minimum(np.maximum(ddtheta, neg_amax), lim.amax)
        v = np.minimum(np.maximum(self.dtheta + dd * dt, neg_vmax), lim.vmax)
        th = self.theta + v * dt
        clipped = (th < lim.lower) | (th > lim.upper)
        self.theta = np.minimum(np.maximum(th, lim.lower), lim.upper)
        self.dtheta = np.where(clipped, 0.0, v)
        self.ddtheta = dd


class FixedPosture(GatedMotionClock):
    """The stiff baseline: hold the motion's nominal posture, no balance control."""

    name = "fixed"

    def __init__(
        self, kin: RobotKinematics | None = None, motion: MotionTargets | None = None
    ) -> None:
        self.kin = kin or RobotKinematics.default()
        self.motion = motion or motion_targets("double")
        self.last = TickRecord()
        self.gate = contact_gate(self.motion, self.kin.params)
        self.tick = 0

    def reset(self, rng: np.random.Generator | None = None) -> None:
        self.tick = 0
        self.gate.reset()

    def command(
        self,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        x: np.ndarray | None = None,
        loads: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The motion's posture at the gated motion tick (see BalanceController.command)."""
        theta = np.array(self.motion.target(self.tick).theta, dtype=float)
        self.tick = self.gate.advance(self.tick, loads, x)
        return theta, np.zeros(len(JOINT_NAMES))
