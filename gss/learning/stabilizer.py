"""The run-time global self-stabilizer (Section 3.1, Fig. 5; docs/design.md#learned-stabilizer).

Every tick: x → V_jk(x) of the 105 (action, formula) functions → per action the formula with the
largest supported value, V_Aj = max_k V_jk (Eq. 18) → B(x) from the learned joint mapping
(Eq. 24) → the 12 actions maximising Σ V_A − ω Σ c_ij with AB well conditioned (Eq. 16–17) →
q at the chosen formulas → θ̈ = (AB)⁻¹ A q (Eq. 14) → servo command. The task targets and the
formulas themselves are those of the model-based controllers (gss.control); only the choices are
learned. In double stance the six second-foot actions are always kept: they are the closed
chain's constraint, not a balance choice (every Table 5 controller keeps them too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gss.catalog import (
    CONTROL_DT,
    CONTROLLER_NAMES,
    FAMILIES,
    MOTIONS,
    applies,
    parse_controller,
)
from gss.control.actions import N_ACTIONS, N_LEVELS, SWING
from gss.control.control_law import mutual_influence
from gss.control.controllers import (
    BalanceController,
    acting_family,
    selection,
    usable_families,
)
from gss.control.gains import gains
from gss.control.targets import MotionTargets, stance_code
from gss.learning.model import GssModel
from gss.learning.selection import Choice, objective, select_actions
from gss.learning.values import action_values
from robot_io.kinematics import RobotKinematics

# Which B the control law uses. "analytic" (default): pinocchio's rows, as the model-based
# controllers use. "learned": the RBF mapping of the model; in double stance its rows are only
# identifiable up to the closed chain's constraint rows (θ̈ never leaves their null space in
# the data), see the note in gss.studies.mapping_check.
MAPPINGS = ("analytic", "learned")
DEFAULT_LEVEL = 2  # formula for an action whose values have no support at x
# How the 12 actions and their formulas are chosen.
#   "free": Eq. 16–17 over all actions (greedy + swaps), each action at its best formula (Eq. 18).
#   "families": Eq. 16 restricted to the Table 5 selections, each action at its best formula.
#   "controllers": Eq. 16 restricted to the 18 (selection, level) pairs of Table 5, one level
#       for all 12 actions, with a hysteresis `margin` (value units) before switching.
#   "options": the same 18 pairs and rules, scored by the model's controller values V_c(x)
#       (gss.learning.options) instead of sums of action values.
# The restricted forms stay where the data has support: an action's value is its
# Eq. 21 share of the return of the controllers that ran it, so a sum over a mix of actions
# never run together double-counts (measured: "free" picks CoM, ZMP and moment rows together
# and falls; docs/design.md#action-selection).
SELECTIONS = ("controllers", "families", "free", "options")
ONE_LEVEL = ("controllers", "options")  # selections of a Table 5 controller: one level for all
DEFAULT_MARGIN = 0.5
# Shortest time a choice is kept in "controllers" mode: the values are returns of controllers
# that ran for at least the data's shortest stretch (gss.control.switching.MIN_HOLD_S); a choice
# remade every tick chatters between formulas, which no controller in the data ever did.
DEFAULT_DWELL = 0.25
# Keep the current controller while its score is at least this fraction of the standing return
# 1/(1 − γ), i.e. while its value predicts no fall within the horizon: there the gaps between
# controllers are within the values' noise, and the plain rule's short excursions to other
# families were what made it fall (measured: Table 9 row 4 with impacts, 50 seeds,
# 16/50 without the floor and 28/50 with 0.6; sim-tilt double 8/50 and 2/50 without,
# 9/50 and 4/50 with). 0 switches it off.
DEFAULT_FLOOR = 0.6
# A home controller ("home=TC1"; "none": off) is where an episode starts, and left only where its
# own score is below the floor (its value predicts a fall) and another's is higher by the margin;
# the stabilizer goes back once the home's score is at the floor again (after the dwell). It may
# differ per motion and from the platform's first impact on ("home=single+impacts:FC2/TC1": FC2
# on one leg once the platform has jolted, TC1 otherwise), since the best controller does
# (docs/design.md#home-per-cell); a foot family's home acts as its torso counterpart where it has
# no free swing foot, as that Table 5 controller does.
# A model may carry its own selection, floor and home (`gss train --selection/--floor/--home`);
# these defaults apply to one that does not.
DEFAULT_HOME = None
# An impact, for the home rule: the platform's roll, pitch or yaw acceleration above this (rad/s²).
# Ten times the Section 5.1 preset's limit (60°/s²) and half the peak of a calibrated impact's
# 20 ms ramp (2 × 12.75°/s / 20 ms ≈ 22 rad/s²; tests/test_learning_selection.py holds both).
IMPACT_ACC = 10.0
HomeKey = tuple[str | None, bool]  # (motion or None for every motion, after the first impact)
UNSUPPORTED = 1e3  # value of a pair with no data support at x (never preferred)
# 0/1 selection rows of the Table 5 families (the "controllers" selection scores them at once)
_FAMILY_INDEX = {f: i for i, f in enumerate(FAMILIES)}
_FAMILY_MASK = np.array([np.isin(np.arange(N_ACTIONS), selection(f)) for f in FAMILIES], float)
_FAMILY_ROWS: dict[tuple[str, ...], np.ndarray] = {}
_FAMILY_SELECTED = {f: np.flatnonzero(row) for f, row in zip(FAMILIES, _FAMILY_MASK, strict=True)}


_CONTROLLER_INDEX = {parse_controller(name): i for i, name in enumerate(CONTROLLER_NAMES)}
# what "options" ticks log as action values: none is evaluated in that mode
_NO_VALUES = np.full((N_ACTIONS, N_LEVELS), -np.inf)
_NO_VALUES.flags.writeable = False
_NO_SUPPORT = np.zeros((N_ACTIONS, N_LEVELS), dtype=bool)
_NO_SUPPORT.flags.writeable = False


def _family_rows(families: tuple[str, ...]) -> np.ndarray:
    """(k, 35) 0/1 selection rows of the given families (a tick asks for one of a few sets)."""
    rows = _FAMILY_ROWS.get(families)
    if rows is None:
        rows = _FAMILY_ROWS[families] = _FAMILY_MASK[[_FAMILY_INDEX[f] for f in families]]
    return rows


@dataclass
class Decision:
    """What the stabilizer chose at one tick (logged, and shown as action switching)."""

    # V_A; on a tick that kept its controller only that controller's actions (−inf elsewhere)
    values: np.ndarray = field(default_factory=lambda: np.full(N_ACTIONS, -np.inf))
    formula: np.ndarray = field(default_factory=lambda: np.zeros(N_ACTIONS, dtype=int))
    selected: np.ndarray = field(default_factory=lambda: np.zeros(12, dtype=int))
    cond: float = 1.0
    feasible: bool = True
    supported: int = 0  # actions with at least one supported formula


class GlobalStabilizer(BalanceController):
    """The learned stabilizer; `x` (the 113 estimated system variables) is required each tick."""

    def __init__(
        self,
        model: GssModel | str | None = None,
        kin: RobotKinematics | None = None,
        motion: MotionTargets | None = None,
        dt: float = CONTROL_DT,
        mapping: str = "analytic",
        omega: float | None = None,
        selection: str | None = None,
        margin: float = DEFAULT_MARGIN,
        dwell: float = DEFAULT_DWELL,
        support: bool = False,
        floor: float | None = None,
        home: str | None = None,
    ) -> None:
        if mapping not in MAPPINGS:
            raise ValueError(f"mapping must be one of {MAPPINGS}, got {mapping!r}")
        self.learned = model if isinstance(model, GssModel) else GssModel.load(model)
        self.mapping_kind = mapping
        self.omega = float(self.learned.meta.get("omega", 0.1) if omega is None else omega)
        # selection, floor and home not given: the model's own (`gss train --selection …`)
        meta = self.learned.meta
        self.selection_kind = selection or meta.get("selection", "controllers")
        self.margin = float(margin)
        self.require_support = bool(support)
        floor = check_floor(float(meta.get("floor", DEFAULT_FLOOR)) if floor is None else floor)
        if self.selection_kind == "options" and self.learned.options is None:
            raise ValueError(
                "selection=options needs a model with controller values (train it again)"
            )
        # the score below which the current controller is no longer trusted (None: off)
        gamma = (
            self.learned.options.gamma
            if self.selection_kind == "options"
            else float(self.learned.meta.get("gamma", 0.99))
        )
        stand = 1.0 / (1.0 - gamma)
        self.floor_value = float(floor) * stand if floor > 0 else None
        self.dwell_ticks = max(1, int(round(float(dwell) / dt)))
        self._held = 0
        self.current: tuple[str, int] | None = None  # (family, level) in "controllers" mode
        self.homes = check_home(meta.get("home", DEFAULT_HOME) if home is None else home)
        self._watch_impacts = any(after for _, after in self.homes)
        if self.selection_kind not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
        self.level_gains = [gains(level) for level in range(1, N_LEVELS + 1)]
        super().__init__(f"TB{DEFAULT_LEVEL}", kin, motion, dt)
        self.name = "gss"
        self.gains = self.level_gains[DEFAULT_LEVEL - 1]  # joint-limit ε of the middle level
        self.impacted = False  # whether the platform has jolted this episode (`IMPACT_ACC`)
        self.home = home_for(self.homes, self.motion.motion.name, False)  # (family, level)|None
        self.decision = Decision()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        super().reset(rng)
        self.current, self._held = None, 0
        self.impacted = False
        self.home = home_for(self.homes, self.motion.motion.name, False)

    def _see_impacts(self, platform_acc: np.ndarray) -> None:
        """From the platform's first impact on, the home of the impacts (if one is given)."""
        if self._watch_impacts and not self.impacted:
            if float(np.abs(np.asarray(platform_acc)[3:]).max()) > IMPACT_ACC:
                self.impacted = True
                self.home = home_for(self.homes, self.motion.motion.name, True)

    def command(
        self,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        x: np.ndarray | None = None,
        loads: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        if x is None:
            raise ValueError("the global self-stabilizer needs the system variables x each tick")
        x = self.last_x = np.asarray(x, dtype=float)
        self.loads = loads
        self._see_impacts(platform_acc)
        target, platform, state = self.task_state(platform_pose, platform_vel, platform_acc)
        code = stance_code(target.stance)
        if self.mapping_kind == "learned":
            b, offset, avail = self.learned.mapping(code, x)
        else:
            b, offset, avail = state.B, state.offset, None  # every action has its row
        double = len(target.stance) == 2
        families = usable_families(target)  # no foot family without a free swing foot
        if self.selection_kind == "options":  # the controller values alone choose
            choice, level = self._option_choice(x, families)
            kept = choice, level, _NO_VALUES, _NO_SUPPORT  # no action value is needed
        else:
            kept = self._keep_current(x, b, families)
        if kept is None:
            v, sup = self.learned.action_values(x)
        else:  # only the current controller's values were needed (or none)
            choice, level, v, sup = kept
        va, formula = action_values(v, sup)
        if avail is not None:
            va = np.where(avail, va, -np.inf)
        if self.selection_kind in ONE_LEVEL:
            if kept is None:
                scores, ok = self._scores(x, v, sup, b, families)
                choice, level = self._best_controller(scores, ok, families)
            levels = np.full(N_ACTIONS, level)
        else:
            levels = np.where(formula >= 0, formula + 1, DEFAULT_LEVEL)
            if self.selection_kind == "families":
                choice = best_family(va, b, self.omega, families)
            else:
                choice = select_actions(
                    va, b, 12, omega=self.omega, required=SWING if double else None
                )
        target = self.swing_target(target, state, choice.selected)
        if self.selection_kind in ONE_LEVEL:  # a Table 5 controller: one level, one evaluation
            q = self.adjust(state, target, platform, self.level_gains[level - 1])
            dominant = level
        else:
            q = np.zeros(N_ACTIONS)
            for lv in np.unique(levels):  # ≤ 3 levels
                at = levels == lv
                q[at] = self.adjust(state, target, platform, self.level_gains[lv - 1])[at]
            # the joint-limit neighbourhood (Table 6 ε) of the level most of the selection uses
            dominant = int(np.argmax(np.bincount(levels[choice.selected], minlength=N_LEVELS + 1)))
        self.gains = self.level_gains[dominant - 1]
        self.apply(choice.selected, levels, q, b, offset)
        d = self.decision
        d.values, d.formula, d.selected = va, levels, choice.selected
        d.cond, d.feasible = choice.cond, choice.feasible
        d.supported = int(np.isfinite(va).sum())
        return self.theta.copy(), self.dtheta.copy()

    def _keep_current(
        self, x: np.ndarray, b: np.ndarray, families: tuple[str, ...]
    ) -> tuple[Choice, int, np.ndarray, np.ndarray] | None:
        """The tick's choice when `_best_controller` would keep the current controller whatever
        the others score: within the dwell, or (with a floor) while the current's own score is
        at the floor. Then only that controller's 12 value functions are evaluated (none within
        the dwell), a sixth of the bases or nothing, and the choice is the same as the full
        rule's bit for bit (tests/test_gss_stabilizer_fast.py). None: every value is needed.

        Returns the choice, its level and the values (35, 3) and support that were evaluated
        (−inf/False elsewhere)."""
        cur = self.current
        if (
            self.selection_kind != "controllers"
            or cur is None
            or cur[0] not in families
            or self.home is not None
            or self.require_support
        ):
            return None
        if self._held < self.dwell_ticks:
            v = np.full((N_ACTIONS, N_LEVELS), -np.inf)
            sup = np.zeros((N_ACTIONS, N_LEVELS), dtype=bool)
            score = float("nan")
        else:
            if self.floor_value is None:
                return None
            v, sup = self.learned.level_values(x, selection(cur[0]), cur[1])
            score, rounding = self.controller_score(v, b, cur[0], cur[1])
            if not abs(score - self.floor_value) > rounding:  # too close to call (or NaN):
                # the full rule's own sum, where the entries it does not select (here
                # −UNSUPPORTED) are multiplied by 0
                scores = self.controller_scores(v, b, families)
                score = float(scores[families.index(cur[0]), cur[1] - 1])
            if not score >= self.floor_value:
                return None
        self._held += 1
        return Choice(selection(cur[0]), score, 1.0, True), cur[1], v, sup

    def _option_choice(self, x: np.ndarray, families: tuple[str, ...]) -> tuple[Choice, int]:
        """The "options" rule's choice (`_best_controller` over the controller values),
        evaluating only the values that decide it.

        Where the rule keeps a controller whatever the others score (the home while its value
        is at the floor or within the dwell, the current one within the dwell or at the floor)
        only the home's and the current controller's own values are evaluated; the choice, its
        score and the dwell count are then the full rule's (tests/test_gss_stabilizer_fast.py).
        """
        kept = None if self.require_support else self._kept_option(x, families)
        if kept is not None:
            best, score = kept
            self._held = self._held + 1 if best == self.current else 1
            self.current = best
            return Choice(selection(best[0]), score, 1.0, True), best[1]
        scores, ok = self._scores(x, _NO_VALUES, _NO_SUPPORT, None, families)
        return self._best_controller(scores, ok, families)

    def _kept_option(
        self, x: np.ndarray, families: tuple[str, ...]
    ) -> tuple[tuple[str, int], float] | None:
        """(controller, score) where `_best_controller` keeps one without looking at the
        others (the branches there, in their order); None where the others are needed."""
        cur, floor = self.current, self.floor_value
        if cur is not None and cur[0] not in families:
            return None
        settled = cur is not None and self._held >= self.dwell_ticks
        home = self._home_in(families)
        if home is not None:
            if cur is None or cur == home or settled:
                h = self._option_score(x, home)
                if not settled or (floor is not None and h >= floor):
                    return home, h  # not yet free to leave it, its value trusted, or back home
                if cur == home:
                    return None
            c = self._option_score(x, cur)  # away from home, the current rule below applies
            if not settled or (floor is not None and c >= floor):
                return cur, c
            return None
        if cur is None:
            return None
        c = self._option_score(x, cur)
        if not settled or (floor is not None and c >= floor):
            return cur, c
        return None

    def _home_in(self, families: tuple[str, ...]) -> tuple[str, int] | None:
        """The home as it acts where only `families` may: itself, or a foot family's torso
        counterpart at its level (`acting_family`); None without a home."""
        if self.home is None:
            return None
        family = acting_family(self.home[0], families)
        return None if family is None else (family, self.home[1])

    def _option_score(self, x: np.ndarray, controller: tuple[str, int]) -> float:
        """One controller's score as `_scores` gives it (an unsupported value: −UNSUPPORTED)."""
        v, _ = self.learned.controller_value(x, _CONTROLLER_INDEX[controller])
        return v if math.isfinite(v) else -UNSUPPORTED

    def controller_score(
        self, v: np.ndarray, b: np.ndarray, family: str, level: int
    ) -> tuple[float, float]:
        """One controller's Eq. 16 score from its own 12 rows, and a bound on its rounding.

        The same terms as its entry of `controller_scores`, summed in another order (that
        one's matrix products run over all 35 rows), so the two can differ in the last bits;
        the bound is far above that. `_keep_current` takes this score only where it is clear
        of the floor by more than the bound, so the decision is the full rule's.
        """
        rows = _FAMILY_SELECTED[family]
        vv = [u if math.isfinite(u) else -UNSUPPORTED for u in v[rows, level - 1].tolist()]
        c = float(mutual_influence(b[rows]).sum())  # sᵀCs over the selection's 12 × 12
        bound = 1e-9 * (sum(map(abs, vv)) + abs(self.omega) * c)
        return sum(vv) - self.omega * c, bound

    def controller_scores(
        self, v: np.ndarray, b: np.ndarray, families: tuple[str, ...]
    ) -> np.ndarray:
        """(families, levels): Σ V_jk − ω sᵀCs of each Table 5 controller (Eq. 16).

        v (35, levels) are the pair values at x (`GssModel.action_values`); an unsupported
        value counts as −UNSUPPORTED. s is a family's 0/1 selection row, so Σ V_jk = s·V and
        sᵀCs is the selection's mutual influence: two small matrix products for all of them.
        """
        c = mutual_influence(b)
        vv = np.where(np.isfinite(v), v, -UNSUPPORTED)
        s = _family_rows(families)  # (k, 35)
        penalty = self.omega * np.einsum("ij,ij->i", s @ c, s)
        return s @ vv - penalty[:, None]  # families in the given (Table 5) order

    def _scores(
        self,
        x: np.ndarray,
        v: np.ndarray,
        sup: np.ndarray,
        b: np.ndarray,
        families: tuple[str, ...],
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(families, levels) scores of the usable controllers and, with `require_support`,
        which of them have data support at x (None: support not required).

        "controllers": Eq. 16 over the action values (`controller_scores`), supported where every
        selected value is; "options": the controller values V_c(x) and their own support."""
        rows = [_FAMILY_INDEX[f] for f in families]
        if self.selection_kind == "options":
            vc, okc = self.learned.controller_values(x)
            scores = np.where(np.isfinite(vc), vc, -UNSUPPORTED).reshape(-1, N_LEVELS)[rows]
            ok = okc.reshape(-1, N_LEVELS)[rows]
        else:
            scores = self.controller_scores(v, b, families)
            ok = _family_rows(families) @ (~(sup & np.isfinite(v))) == 0
        return scores, ok if self.require_support else None

    def _best_controller(
        self, scores: np.ndarray, ok: np.ndarray | None, families: tuple[str, ...]
    ) -> tuple[Choice, int]:
        """The Table 5 controller with the largest score (`_scores`), with hysteresis.

        With `require_support` (run-time option `support=1`; off by default: measured, it was
        within noise in double stance and lost a single-stance episode the plain rule holds)
        only a controller whose every value has data support at x (`ok`,
        docs/design.md#value-learning) can be switched to, as an extrapolated value is no
        evidence for taking it. A current controller that has left its data's support is then
        left for the best supported one (after the dwell) without the margin; with nothing
        supported the current one is kept, and before any choice the largest score decides.

        With a `floor` (option `floor=f`, a fraction of the return of standing at full reward,
        1/(1 − γ)), a current controller whose score is at or above f/(1 − γ) is kept whatever
        the others score: its value predicts no fall within the horizon, and the gaps between
        controllers there are within the values' noise (docs/design.md#action-selection),
        and this is checked before the support rule. Below the floor the rule above decides.

        With a `home` controller (option `home=TC1`), an episode starts there and stays while its
        score is at the floor; below it, the home is left (after the dwell) for a controller
        scoring above it by the margin, and taken again once its score is back at the floor.
        """
        pick = scores if ok is None or not ok.any() else np.where(ok, scores, -np.inf)
        i, j = np.unravel_index(int(np.argmax(pick)), pick.shape)  # first maximum
        best = (families[i], int(j) + 1)
        cur = self.current
        home = self._home_in(families)
        if home is not None:
            hi, hj = families.index(home[0]), home[1] - 1
            # without a floor nothing says the home's value predicts no fall: the plain rule
            trusted = self.floor_value is not None and scores[hi, hj] >= self.floor_value
            settled = cur is not None and self._held >= self.dwell_ticks
            if cur is None or cur == home:
                leave = (
                    settled
                    and not trusted
                    and scores[i, j] > scores[hi, hj] + self.margin
                    and (ok is None or bool(ok[i, j]))
                )
                if not leave:
                    best, i, j = home, hi, hj
                cur = None  # decided here, not by the rule below
            elif settled and trusted:
                best, i, j, cur = home, hi, hj, None  # back home
        if cur is not None and cur[0] in families:
            ci, cj = families.index(cur[0]), cur[1] - 1
            if (
                self._held < self.dwell_ticks
                or (self.floor_value is not None and scores[ci, cj] >= self.floor_value)
                or (ok is not None and not ok[i, j])  # nothing supported: no evidence to switch
                or ((ok is None or ok[ci, cj]) and scores[i, j] <= scores[ci, cj] + self.margin)
            ):
                best, i, j = cur, ci, cj
        self._held = self._held + 1 if best == self.current else 1
        self.current = best
        return Choice(selection(best[0]), float(scores[i, j]), 1.0, True), best[1]


def best_family(va: np.ndarray, b: np.ndarray, omega: float, families: tuple[str, ...]) -> Choice:
    """Eq. 16 over the given Table 5 selections (`usable_families`)."""
    c = mutual_influence(b)
    best: Choice | None = None
    for fam in families:
        sel = selection(fam)  # in Table 5 order, so the limit rule breaks ties as TC1 etc. do
        e = objective(np.where(np.isfinite(va), va, -1e6), c, sel, omega)
        if best is None or e > best.objective:
            best = Choice(sel, e, 1.0, True)
    assert best is not None
    return best


def check_floor(floor: float, name: str = "floor") -> float:
    """The floor as a float; a ValueError naming `name` outside [0, 1) (0: off)."""
    if not 0.0 <= float(floor) < 1.0:
        raise ValueError(
            f"{name} is a fraction of the standing return in [0, 1) (0: off); got {floor}"
        )
    return float(floor)


def check_home(home: str | None) -> dict[HomeKey, tuple[str, int]]:
    """The home per motion and impact regime, as `home_for` looks it up.

    'TC1' → {(None, False): ('TC', 1)} (always TC1); 'single:FC2/TC1' → FC2 on one leg, TC1
    otherwise; 'single+impacts:FC2/TC1' → FC2 on one leg from the platform's first impact on,
    TC1 otherwise ('impacts:…' for every motion); None or 'none' → {} (no home). A ValueError
    naming what is wrong for anything else."""
    if home is None or home == "none":
        return {}
    homes: dict[HomeKey, tuple[str, int]] = {}
    for item in home.split("/"):
        where, _, name = item.rpartition(":")
        motion, plus, tag = where.partition("+")
        if motion == "impacts" and not plus:
            motion, tag = "", "impacts"
        key = (motion or None, bool(tag))
        if key[0] is not None and key[0] not in MOTIONS:
            raise ValueError(
                f"home {item!r}: unknown motion {motion!r}; use one of {', '.join(MOTIONS)}"
            )
        if tag not in ("", "impacts") or (plus and not tag):
            raise ValueError(f"home {item!r}: only '+impacts' may follow a motion")
        if name not in CONTROLLER_NAMES:
            raise ValueError(
                f"home must be a Table 5 controller (TC1 … FB3), per motion and impacts as in "
                f"'single+impacts:FC2/TC1', or none; got {home!r}"
            )
        if key in homes:
            raise ValueError(f"home {home!r} names {where or 'the default'} twice")
        if key[0] is not None and not applies(name, key[0]):
            raise ValueError(f"home {item!r}: {name} does not apply to {key[0]}")
        homes[key] = parse_controller(name)
    return homes


def home_for(
    homes: dict[HomeKey, tuple[str, int]], motion: str, impacted: bool
) -> tuple[str, int] | None:
    """The home of this motion, before or after the first impact: the most specific entry
    (motion and impacts, impacts, motion, the default) that `check_home` gave; None if none."""
    keys = [(motion, True), (None, True)] if impacted else []
    for key in (*keys, (motion, False), (None, False)):
        if key in homes:
            return homes[key]
    return None


def parse_learned(name: str) -> tuple[str | None, dict]:
    """'gss[:PATH][?selection=…&mapping=…&omega=…&margin=…&dwell=…&support=0|1&floor=f&home=H]'.

    H is a Table 5 controller, or one per motion and impacts ('single+impacts:FC2/TC1',
    see `check_home`).

    Returns the model path (None: the embedded model) and the GlobalStabilizer options.
    """
    rest = name[len("gss") :]
    rest, _, query = rest.partition("?")
    path = rest[1:] if rest.startswith(":") else None
    if rest and not rest.startswith(":"):
        raise ValueError(f"bad learned-stabilizer name {name!r}")
    options: dict = {}
    for item in filter(None, query.split("&")):
        key, _, value = item.partition("=")
        if key in ("omega", "margin", "dwell", "floor"):
            options[key] = _number(key, value, name)
        elif key in ("selection", "mapping", "home"):
            options[key] = value
        elif key == "support":
            if value not in ("0", "1"):
                raise ValueError(f"support must be 0 or 1 in {name!r}")
            options[key] = value == "1"
        else:
            raise ValueError(
                f"unknown option {key!r} in {name!r} "
                "(selection, mapping, omega, margin, dwell, support, floor, home)"
            )
    return path or None, options


def _number(key: str, value: str, name: str) -> float:
    """A numeric option; the error names the option, not just the text float() saw."""
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"{key} must be a number, got {value!r} in {name!r}") from None
    if not np.isfinite(number):
        raise ValueError(f"{key} must be a finite number, got {value!r} in {name!r}")
    return number


def check_learned(name: str) -> None:
    """Parse the options and read the model file now, so a typo in either fails before any
    episode runs instead of showing up as a stabilizer that always falls."""
    path, options = parse_learned(name)
    if options.get("mapping", MAPPINGS[0]) not in MAPPINGS:
        raise ValueError(f"mapping must be one of {MAPPINGS}, got {options['mapping']!r}")
    if options.get("selection", SELECTIONS[0]) not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {options['selection']!r}")
    check_floor(options.get("floor", 0.0))
    check_home(options.get("home"))
    if path is not None:
        GssModel.load(path)
