"""The names every part of gss agrees on: controllers, motions, impacts and the control period.

A leaf module (it imports nothing heavier than the robot's parameter module), so the CLI, the
configuration, the nodes and the studies can name and check controllers without loading the
control law, pinocchio or pybullet. Building a controller from its name is
`gss.episode.factory.make_controller`.
"""

from __future__ import annotations

import re

from robot_io.robot_model import CONTROL_DT

__all__ = [
    "CONTROL_DT",
    "CONTROLLER_NAMES",
    "FAMILIES",
    "FIXED",
    "FOOT_FAMILIES",
    "IMPACTS",
    "LEARNED",
    "LEVELS",
    "MOTIONS",
    "REGIME",
    "SWITCH",
    "applies",
    "check_controller",
    "check_motion",
    "controller_names",
    "parse_controller",
]

FAMILIES = ("TC", "FC", "TE", "FE", "TB", "FB")  # Table 5
FOOT_FAMILIES = frozenset({"FC", "FE", "FB"})  # they balance with a swing foot
LEVELS = (1, 2, 3)  # Table 6's parameter levels
CONTROLLER_NAMES = tuple(f"{f}{lvl}" for f in FAMILIES for lvl in LEVELS)
MOTIONS = ("double", "single", "stepping")  # Section 5's three motions
IMPACTS = ("none", "platform", "push")  # an episode's impact perturbations
FIXED = "fixed"  # the stiff posture: the motion's nominal posture, no balance control
# The global self-stabilizer: "gss" (embedded model) or "gss:PATH", optionally with options
# "?selection=families&mapping=learned&omega=0.2" (gss.learning.stabilizer).
LEARNED = "gss"
SWITCH = "switch"  # random switches between the Table 5 controllers (data generation)
# A Table 5 controller per platform regime, the known answer of an alternating preset
# ("regime?jolt-z=TC1&shake-xy=TE1", gss.control.regime_switch).
REGIME = "regime"

_LEVELLED = re.compile(r"(TC|FC|TE|FE|TB|FB|track)([123])")


def controller_names() -> list[str]:
    """Every controller name a user can give, for help texts and error messages."""
    return [
        *CONTROLLER_NAMES,
        "track1",
        "track2",
        "track3",
        FIXED,
        SWITCH,
        REGIME,
        LEARNED,
        "gss:MODEL",
    ]


def parse_controller(name: str) -> tuple[str, int]:
    """'TB2' → ('TB', 2); also 'track1'..'track3' (tracking selection only), 'fixed',
    'switch' / 'switch?dither=0.1' (random switching, for data), 'regime' /
    'regime?jolt-z=TC1&shake-xy=TE1' (a controller per platform regime) and 'gss' /
    'gss:MODEL.npz' (the learned stabilizer), whose level is 0."""
    if name in (FIXED, SWITCH, REGIME, LEARNED) or name.startswith(
        (LEARNED + ":", LEARNED + "?", SWITCH + "?", REGIME + "?")
    ):
        return name.split(":", 1)[0].split("?", 1)[0], 0
    m = _LEVELLED.fullmatch(name)
    if not m:
        raise ValueError(
            f"unknown controller {name!r}; use one of {', '.join(CONTROLLER_NAMES)}, "
            "track1..3, fixed, switch, regime, gss or gss:MODEL.npz"
        )
    return m.group(1), int(m.group(2))


def check_controller(name: str) -> None:
    """ValueError naming the valid controllers when `name` is not one."""
    try:
        parse_controller(name)
    except ValueError:
        raise ValueError(
            f"unknown controller {name!r}; valid controllers: {', '.join(controller_names())}"
        ) from None


def check_motion(motion: str) -> None:
    """ValueError naming the motions when `motion` is not one."""
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; use one of {', '.join(MOTIONS)}")


def applies(controller: str, motion: str) -> bool:
    """Whether a controller applies to a motion (the foot families need a swing foot)."""
    family, _ = parse_controller(controller)
    check_motion(motion)
    return not (family in FOOT_FAMILIES and motion == "double")
