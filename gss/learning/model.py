"""The trained global self-stabilizer in memory and on disk (docs/design.md#model-file).

Everything run time needs, packed for one vectorised evaluation per tick: the 105 value
functions V_jk (Eq. 18, 20) share one `BasisBank` with their per-basis Q and data mass, and the
joint motion mapping (Eq. 22–24) has one bank per stance configuration (B differs with the
contact constraint) with per-basis rows b_Rij and biases v_ij. The file is a `model_file` npz:
arrays plus a JSON header; no pickle, no training code on the load path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from gss.control.actions import ACTION_NAMES, JOINT, N_ACTIONS, N_LEVELS
from gss.control.targets import STANCES
from gss.estimation.system_variables import VARIABLE_NAMES
from gss.learning.bases import BasisBank
from gss.learning.model_file import load_model, save_model
from gss.learning.options import OptionValues

MODEL_KIND = "global-self-stabilizer"
MODEL_VERSION = 1
N_JOINTS = 12


def default_model_path() -> Path:
    """The model embedded in the package (see README: how it was generated and trained)."""
    return Path(str(files("gss") / "models" / "default.npz"))


@dataclass
class StanceMapping:
    """The RBF networks of the actions learned in one stance configuration."""

    actions: np.ndarray  # (M,) action indices with a network
    bank: BasisBank  # M groups, in the order of `actions`
    rows: np.ndarray  # (total, 12) b_Rij
    bias: np.ndarray  # (total,) v_ij


@dataclass
class GssModel:
    pairs: np.ndarray  # (P, 2) (action, level index 0..2) of each value function
    values: BasisBank  # P groups in the order of `pairs`
    q: np.ndarray  # (total,) per-basis value
    mass: np.ndarray  # (total,) data mass per basis (Σ f̂)
    mappings: dict[int, StanceMapping]  # by stance code (gss.control.targets.STANCES)
    meta: dict[str, Any] = field(default_factory=dict)
    options: OptionValues | None = None  # values of the Table 5 controllers (optional)
    # (actions, level) → (pairs, bank, q) of `level_values`, built on first use
    _parts: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ run time
    def action_values(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V_jk(x) (35, 3) and its support mask; pairs without a function are −inf/False.

        Support is the largest raw affiliation (Eq. 10) of x to the function's bases: a value
        is only trusted where the data that trained it went (docs/design.md#value-learning).
        """
        v, near = self.values.mean_at(x, self.q)
        sup = near >= float(self.meta.get("min_support", 0.05))
        out = np.full((N_ACTIONS, N_LEVELS), -np.inf)
        ok = np.zeros((N_ACTIONS, N_LEVELS), dtype=bool)
        out[self.pairs[:, 0], self.pairs[:, 1]] = v
        ok[self.pairs[:, 0], self.pairs[:, 1]] = sup
        return out, ok

    def level_values(
        self, x: np.ndarray, actions: np.ndarray, level: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """`action_values` of only these actions at one level (1–3); every other entry is
        −inf/False. The same numbers as the whole evaluation, for a fraction of the bases: a
        tick that only checks the current controller's score needs no more."""
        key = (np.asarray(actions, dtype=np.int64).tobytes(), int(level))
        part = self._parts.get(key)
        if part is None:
            mine = np.isin(self.pairs[:, 0], actions) & (self.pairs[:, 1] == level - 1)
            at = np.flatnonzero(mine)
            bank, q = None, None
            if len(at):
                bank, q = self.values.subset(at), self.q[self.values.rows(at)]
            flat = self.pairs[at, 0] * N_LEVELS + self.pairs[at, 1]  # into the (35, 3) outputs
            part = self._parts[key] = (flat, bank, q)
        flat, bank, q = part
        out = np.full((N_ACTIONS, N_LEVELS), -np.inf)
        ok = np.zeros((N_ACTIONS, N_LEVELS), dtype=bool)
        if bank is not None:
            v, near = bank.mean_at(x, q)
            out.flat[flat] = v
            ok.flat[flat] = near >= float(self.meta.get("min_support", 0.05))
        return out, ok

    def controller_values(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V_c(x) of the 18 Table 5 controllers (CONTROLLER_NAMES order; −inf: none) and their
        support, from the option values (gss.learning.options)."""
        return self._option_values().values(x, float(self.meta.get("min_support", 0.05)))

    def controller_value(self, x: np.ndarray, controller: int) -> tuple[float, bool]:
        """One controller's `controller_values` entry (index into CONTROLLER_NAMES) and its
        support, from its own bases alone."""
        options = self._option_values()
        return options.value_of(x, controller, float(self.meta.get("min_support", 0.05)))

    def _option_values(self) -> OptionValues:
        if self.options is None:
            raise ValueError(
                "this model has no controller (option) values; train it again with options on"
            )
        return self.options

    def mapping(self, stance: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Learned b_i(x) (35, 12), biases (35,) and which actions have a network (Eq. 24).

        Single-joint actions are θ̈_j itself by definition (b = e_j, no bias): not learned.
        """
        m = self.mappings.get(int(stance))
        if m is None:
            raise ValueError(
                f"the model has no joint mapping for stance {STANCES[int(stance)]}; train it on "
                "data of a motion with that stance"
            )
        f = m.bank.raw(x)
        tot = np.maximum(m.bank.group_sum(f), 1e-300)
        rows = np.zeros((N_ACTIONS, N_JOINTS))
        bias = np.zeros(N_ACTIONS)
        rows[m.actions] = m.bank.group_sum(f[:, None] * m.rows) / tot[:, None]
        bias[m.actions] = m.bank.group_sum(f * m.bias) / tot
        avail = np.zeros(N_ACTIONS, dtype=bool)
        avail[m.actions] = True
        rows[JOINT] = np.eye(N_JOINTS)
        bias[JOINT] = 0.0
        avail[JOINT] = True
        return rows, bias, avail

    # ------------------------------------------------------------------ file
    def save(self, path: str | Path) -> None:
        arrays: dict[str, np.ndarray] = {"pairs": self.pairs, "q": self.q, "mass": self.mass}
        arrays.update({f"values.{k}": v for k, v in self.values.to_arrays().items()})
        for code, m in self.mappings.items():
            arrays[f"map{code}.actions"] = m.actions
            arrays[f"map{code}.rows"] = m.rows
            arrays[f"map{code}.bias"] = m.bias
            arrays.update({f"map{code}.{k}": v for k, v in m.bank.to_arrays().items()})
        o = self.options
        if o is not None:
            arrays.update(
                {"options.controllers": o.controllers, "options.q": o.q, "options.mass": o.mass}
            )
            arrays.update({f"options.{k}": v for k, v in o.bank.to_arrays().items()})
        meta = {
            **self.meta,
            "kind": MODEL_KIND,
            "model_version": MODEL_VERSION,
            "variables": list(VARIABLE_NAMES),
            "actions": list(ACTION_NAMES),
            "stances": [list(s) for s in STANCES],
            "mapping_stances": sorted(int(c) for c in self.mappings),
            "option_gamma": None if o is None else o.gamma,
        }
        save_model(path, arrays, meta)

    @classmethod
    def load(cls, path: str | Path | None = None) -> GssModel:
        """Read a model file (default: the embedded model); any mismatch raises ValueError."""
        path = Path(path) if path is not None else default_model_path()
        if not path.exists():
            raise FileNotFoundError(f"no model file at {path} (train one with `gss train`)")
        arrays, meta = load_model(path)
        if meta.get("kind") != MODEL_KIND or meta.get("model_version") != MODEL_VERSION:
            raise ValueError(f"{path}: not a version-{MODEL_VERSION} {MODEL_KIND} model")
        if meta.get("variables") != list(VARIABLE_NAMES) or meta.get("actions") != list(
            ACTION_NAMES
        ):
            raise ValueError(f"{path}: trained on a different variable or action list")
        try:
            n_vars = len(VARIABLE_NAMES)

            def bank(prefix: str) -> BasisBank:
                return BasisBank.from_arrays(
                    arrays[f"{prefix}.gather"],
                    arrays[f"{prefix}.means"],
                    arrays[f"{prefix}.prec_chol"],
                    arrays[f"{prefix}.offsets"],
                    n_vars,
                )

            values = bank("values")
            mappings = {
                int(c): StanceMapping(
                    arrays[f"map{c}.actions"].astype(np.int64),
                    bank(f"map{c}"),
                    arrays[f"map{c}.rows"],
                    arrays[f"map{c}.bias"],
                )
                for c in meta["mapping_stances"]
            }
            options = None
            if meta.get("option_gamma") is not None:
                options = OptionValues(
                    arrays["options.controllers"].astype(np.int64),
                    bank("options"),
                    arrays["options.q"],
                    arrays["options.mass"],
                    float(meta["option_gamma"]),
                )
            model = cls(
                arrays["pairs"].astype(np.int64),
                values,
                arrays["q"],
                arrays["mass"],
                mappings,
                meta,
                options,
            )
        except KeyError as e:
            raise ValueError(f"{path}: model file lacks array {e}") from None
        model.check()
        return model

    def check(self) -> None:
        """Shapes agree with each other (a damaged or hand-edited file fails here, not mid-run)."""
        total = int(self.values.offsets[-1])
        if (
            self.pairs.ndim != 2
            or self.pairs.shape[1] != 2
            or len(self.pairs) != self.values.n_groups
            or self.q.shape != (total,)
            or self.mass.shape != (total,)
            or np.any(self.pairs[:, 0] >= N_ACTIONS)
            or np.any(self.pairs[:, 1] >= N_LEVELS)
            or not np.all(np.isfinite(self.q))
        ):
            raise ValueError("model value functions are inconsistent")
        for code, m in self.mappings.items():
            t = int(m.bank.offsets[-1])
            if (
                len(m.actions) != m.bank.n_groups
                or m.rows.shape != (t, N_JOINTS)
                or m.bias.shape != (t,)
                or not 0 <= code < len(STANCES)
            ):
                raise ValueError(f"model joint mapping for stance {code} is inconsistent")
        if self.options is not None:
            self.options.check(len(VARIABLE_NAMES))
