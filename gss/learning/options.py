"""Values of the 18 Table 5 controllers as options (docs/design.md#option-values).

Beside the paper's per-(action, formula) values, a model can hold one value V_c(x) per Table 5
controller c: the discounted return of running c from x, learned by the same soft-aggregation TD
(gss.learning.values) on the ticks where c ran, each bootstrapping its own value, with the whole
per-tick reward (no Eq. 21 share). `selection=options` chooses between controllers by these.

They differ from the action values in what they look at and how far ahead: the platform's state
(its pose, rates and accelerations; the disturbance the controllers differ in how they meet),
a horizon of seconds, and bases a tenth of a variable's spread wide. Each choice was measured on
the known-answer benchmark (docs/design.md#option-values): with the robot's variables among the
candidates, mRMR picks the proximate predictors of a fall (flip, torso height) and the regime
never reaches the values; at 0.5–2 s the data's returns barely separate the regimes; at the
action values' width a platform variable gets a handful of bases and the value is flat in it.
This module is what run time needs; gss.learning.train_options fits them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gss.catalog import CONTROLLER_NAMES, FAMILIES
from gss.control.actions import JOINT, N_ACTIONS
from gss.control.controllers import selection
from gss.estimation.system_variables import GROUPS
from gss.learning.bases import BasisBank

N_CONTROLLERS = len(CONTROLLER_NAMES)
DEFAULT_GROUPS = ("platform", "dplatform", "ddplatform")
_NONJOINT = np.setdiff1d(np.arange(N_ACTIONS), JOINT)
# (6, 23) the Table 5 selections over the actions that are not single-joint rows
_SELECTIONS = np.array([np.isin(_NONJOINT, selection(f)) for f in FAMILIES])


def controller_labels(active: np.ndarray, level: np.ndarray) -> np.ndarray:
    """(n,) index into CONTROLLER_NAMES of the Table 5 controller that ran each tick, −1 if none.

    The family is the one whose selection holds every active non-joint action and most of them
    (the joint-limit rule swaps single-joint rows in for some: Eq. 15); the level is the one all
    of them share. Ticks of other selections (the learned stabilizer's free choice, mixed
    levels) get −1."""
    act = np.asarray(active)[:, _NONJOINT] > 0
    lv = np.where(act, np.asarray(level)[:, _NONJOINT], 0)
    inside = act.astype(np.int32) @ _SELECTIONS.T.astype(np.int32)  # (n, 6)
    outside = act.sum(axis=1, keepdims=True) - inside
    fit = np.where(outside == 0, inside, -1)
    fam = np.argmax(fit, axis=1)
    top = lv.max(axis=1)
    one_level = (np.where(act, lv, top[:, None]) == top[:, None]).all(axis=1)
    ok = (fit.max(axis=1) > 0) & one_level & (top >= 1)
    return np.where(ok, fam * 3 + top - 1, -1)


def option_candidates(names: tuple[str, ...] = DEFAULT_GROUPS) -> np.ndarray:
    """Indices of the system variables in the given groups (gss.estimation.system_variables)."""
    unknown = [g for g in names if g not in GROUPS]
    if unknown or not names:
        raise ValueError(f"unknown variable group(s) {unknown} (one of {', '.join(GROUPS)})")
    return np.concatenate([np.arange(GROUPS[g].start, GROUPS[g].stop) for g in names])


@dataclass
class OptionValues:
    """V_c(x) of the controllers that had data: their bases share one bank (run time: one pass)."""

    controllers: np.ndarray  # (C,) indices into CONTROLLER_NAMES, in the bank's group order
    bank: BasisBank
    q: np.ndarray  # (total,) per-basis value
    mass: np.ndarray  # (total,) data mass per basis
    gamma: float
    # controller → (its own bank, q) for `value_of`, built on first use
    _single: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def values(self, x: np.ndarray, min_support: float) -> tuple[np.ndarray, np.ndarray]:
        """(18,) V_c(x) (−inf: no function) and (18,) support (largest raw affiliation)."""
        v = np.full(N_CONTROLLERS, -np.inf)
        ok = np.zeros(N_CONTROLLERS, dtype=bool)
        v[self.controllers], near = self.bank.mean_at(x, self.q)
        ok[self.controllers] = near >= min_support
        return v, ok

    def value_of(self, x: np.ndarray, controller: int, min_support: float) -> tuple[float, bool]:
        """V_c(x) of one controller (index into CONTROLLER_NAMES) and its support: bit for bit
        its entry of `values`, from its own bases only (a tick that keeps its controller)."""
        part = self._single.get(controller)
        if part is None:
            at = np.flatnonzero(self.controllers == controller)
            if not len(at):
                part = self._single[controller] = (None, None)
            else:
                g = int(at[0])
                part = self._single[controller] = (
                    self.bank.subset([g]),
                    self.q[self.bank.rows([g])],
                )
        bank, q = part
        if bank is None:
            return -np.inf, False
        v, near = bank.mean_at(x, q)
        return float(v[0]), bool(near[0] >= min_support)

    def check(self, n_vars: int) -> None:
        total = int(self.bank.offsets[-1])
        if (
            self.controllers.ndim != 1
            or len(self.controllers) != self.bank.n_groups
            or np.any((self.controllers < 0) | (self.controllers >= N_CONTROLLERS))
            or self.q.shape != (total,)
            or self.mass.shape != (total,)
            or not np.all(np.isfinite(self.q))
            or not 0.0 < self.gamma < 1.0
            or self.bank.n_vars != n_vars
        ):
            raise ValueError("model option values are inconsistent")
