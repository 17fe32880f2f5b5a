"""The 113 system variables of Table 2, one named, ordered list (docs/design.md#system-variables).

The stabilizer, the recordings and the datasets all index the state vector x through this module,
so the order is defined exactly once. Groups follow Table 2's rows in order; within a group the
pose components are [x, y, z, θ1, θ2, θ3] (Euler 3-2-1: θ1 roll about x, θ2 pitch about y, θ3 yaw
about z), and a leading `d` / `dd` marks the first / second time derivative of the same names.

Frames. Σ_S, the support frame: origin at the support-zone centre (midpoint of the stance sole
centres) on the contact plane, axes those of the platform while the support zone lies flat. When
the support zone flips, Σ_S turns with it (the paper's θ_S is Σ_S relative to Σ_P), so the
torso, CoM, ZMP and wrench rows stay those of the flat-foot model and the flip lives only in the
flip rows (no tipping foot in the CoM/ZMP rows: docs/design.md#task-model). The swing foot rows
are that sole relative to the torso frame Σ_T; in double stance the "swing foot" is the
non-reference foot (the reference foot is the first stance leg). The platform rows are X_P in
the world frame exactly as the platform publishes them (Euler-angle rates, not ω).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from robot_io.robot_model import JOINT_NAMES

POSE_LABELS: tuple[str, ...] = ("x", "y", "z", "th1", "th2", "th3")
XYZ: tuple[str, ...] = ("x", "y", "z")
FLIP_LABELS: tuple[str, ...] = ("th1", "th2")


@dataclass(frozen=True)
class Variable:
    """One entry of x: its name, SI unit, frame and what it is."""

    name: str
    unit: str
    frame: str
    description: str


def _deriv_units(base: str, order: int) -> str:
    return base if order == 0 else f"{base}/s" if order == 1 else f"{base}/s^2"


def _pose_unit(label: str, order: int) -> str:
    return _deriv_units("m" if label in XYZ else "rad", order)


_ORDER_WORD = ("", "rate of ", "acceleration of ")
_PREFIX = ("", "d", "dd")


def _build() -> tuple[tuple[Variable, ...], dict[str, slice], dict[str, slice]]:
    table: list[Variable] = []
    groups: dict[str, slice] = {}
    categories: dict[str, slice] = {}

    def group(name: str, labels, unit_of, frame: str, what: str) -> None:
        start = len(table)
        for label in labels:
            table.append(Variable(f"{name}.{label}", unit_of(label), frame, f"{what} [{label}]"))
        groups[name] = slice(start, len(table))

    def category(name: str, build) -> None:
        start = len(table)
        build()
        categories[name] = slice(start, len(table))

    def triple(base: str, labels, unit_of, frame: str, what: str) -> None:
        for order in range(3):
            group(
                f"{_PREFIX[order]}{base}",
                labels,
                lambda lab, o=order: unit_of(lab, o),
                frame,
                f"{_ORDER_WORD[order]}{what}",
            )

    category(
        "joint",
        lambda: triple(
            "theta", JOINT_NAMES, lambda _l, o: _deriv_units("rad", o), "joint", "joint angle"
        ),
    )
    category("torso", lambda: triple("torso", POSE_LABELS, _pose_unit, "S", "torso pose X_T"))
    category(
        "swing_foot",
        lambda: triple("foot", POSE_LABELS, _pose_unit, "T", "swing sole pose X_F (torso frame)"),
    )
    category("com", lambda: triple("com", XYZ, lambda _l, o: _deriv_units("m", o), "S", "CoM P_C"))
    category("zmp", lambda: group("zmp", ("x", "y"), lambda _l: "m", "S", "ZMP"))

    def wrench() -> None:
        group("force", XYZ, lambda _l: "N", "S", "inertial force F = m c'' at the CoM")
        group("moment", XYZ, lambda _l: "N m", "S", "inertial moment M = dL/dt about the CoM")

    category("inertial", wrench)
    category(
        "flip",
        lambda: triple(
            "flip",
            FLIP_LABELS,
            lambda _l, o: _deriv_units("rad", o),
            "P",
            "support-zone flip θ_S (Σ_S relative to Σ_P)",
        ),
    )
    category(
        "platform",
        lambda: triple("platform", POSE_LABELS, _pose_unit, "world", "platform pose X_P"),
    )
    return tuple(table), groups, categories


VARIABLES, GROUPS, CATEGORIES = _build()
VARIABLE_NAMES: tuple[str, ...] = tuple(v.name for v in VARIABLES)
N_VARIABLES = len(VARIABLE_NAMES)
UNITS: dict[str, str] = {v.name: v.unit for v in VARIABLES}
_INDEX = {name: i for i, name in enumerate(VARIABLE_NAMES)}

if N_VARIABLES != 113 or len(_INDEX) != N_VARIABLES:  # the paper's count; fail at import
    raise RuntimeError(f"system variable table has {N_VARIABLES} entries, expected 113 unique")


def index(name: str) -> int:
    """Position of a variable in x, e.g. index("com.x"); KeyError names the groups."""
    try:
        return _INDEX[name]
    except KeyError:
        raise KeyError(f"unknown system variable {name!r}; groups: {', '.join(GROUPS)}") from None


def indices(names: Iterable[str]) -> list[int]:
    """Positions of several variables, in the given order."""
    return [index(n) for n in names]


def describe() -> str:
    """A plain-text table of every variable (index, name, unit, frame, description)."""
    rows = [
        f"{i:3d}  {v.name:<22} {v.unit:<9} {v.frame:<6} {v.description}"
        for i, v in enumerate(VARIABLES)
    ]
    return "\n".join(rows)


__all__ = [
    "CATEGORIES",
    "GROUPS",
    "N_VARIABLES",
    "UNITS",
    "VARIABLES",
    "VARIABLE_NAMES",
    "Variable",
    "describe",
    "index",
    "indices",
]
