"""Why an episode fell: the contact phase it fell in and what saturated just before.

`gss evaluate` adds both to every row of `episodes.csv` and counts them per cell, so a study can
see whether falls cluster at lift-off, at touchdown or in single support, and whether a joint
limit, the torque limit, a badly conditioned AB, the ZMP on the sole's edge or a slipping sole
came first. Everything is read from the episode's recorded signals and the plant's ground truth
(evaluation only; nothing here feeds a controller).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

import numpy as np

# Contact phases, in the order they are tested: a fall within TRANSITION_S of a lift-off or a
# touchdown is charged to that transition, otherwise to the support it happened in.
PHASES = ("lift-off", "touchdown", "single support", "weight shift", "double support")
SATURATIONS = ("joint position", "joint velocity", "torque", "conditioning", "zmp edge", "slip")
TRANSITION_S = 0.3
WINDOW_S = 0.5  # what saturated in this window before the support started to tip
TIP_ONSET = np.deg2rad(2.0)  # the support has started to tip once its flip angle passes this
JOINT_MARGIN = np.deg2rad(1.0)  # a joint this close to a limit is at it
SATURATED = 0.99  # of the velocity or torque limit
ZMP_EDGE_M = 0.002  # ZMP within this of the support zone's edge (or outside it)
SLIP_M = 0.01  # a stance sole that moved this far on the platform in the window slipped


def _single(stance: np.ndarray) -> np.ndarray:
    """Per tick: single support (gss.control.targets.STANCES codes 2 and 3)."""
    return np.asarray(stance) >= 2


def fall_phase(stance: np.ndarray, theta_d: np.ndarray, k: int, dt: float) -> str:
    """The contact phase of tick `k` (see PHASES) from the stance codes and joint targets."""
    single = _single(stance[: k + 1]).astype(np.int8)
    change = np.diff(single)
    near = round(TRANSITION_S / dt)
    ticks = np.flatnonzero(change) + 1
    recent = ticks[np.abs(ticks - k) <= near]
    if recent.size:
        return "lift-off" if single[recent[-1]] else "touchdown"
    if single[k]:
        return "single support"
    lo = max(0, k - near)
    moving = np.abs(np.diff(theta_d[lo : k + 1], axis=0)).max(initial=0.0) > 1e-7
    return "weight shift" if moving else "double support"


def saturations(
    signals: Mapping[str, np.ndarray],
    diagnostics: Mapping[str, np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    max_velocity: np.ndarray,
    max_torque: np.ndarray,
    k: int,
    dt: float,
) -> list[str]:
    """What reached its limit in the WINDOW_S before the support started to tip on its way to
    the fall at tick `k` (names from SATURATIONS): while it tips, everything saturates."""
    k = tip_onset(np.asarray(signals["flip"]), k)
    sl = slice(max(0, k - round(WINDOW_S / dt)), k + 1)
    pos = np.asarray(signals["joint_pos"])[sl]
    found = []
    if ((pos - lower < JOINT_MARGIN) | (upper - pos < JOINT_MARGIN)).any():
        found.append("joint position")
    if (np.abs(np.asarray(signals["command_vel"])[sl]) >= SATURATED * max_velocity).any():
        found.append("joint velocity")
    if (np.abs(np.asarray(diagnostics["joint_torque"])[sl]) >= SATURATED * max_torque).any():
        found.append("torque")
    if np.asarray(diagnostics["rejected"])[sl].any():
        found.append("conditioning")
    if (np.nan_to_num(np.asarray(signals["support_margin"])[sl], nan=0.0) < ZMP_EDGE_M).any():
        found.append("zmp edge")
    if _slip(diagnostics, signals, sl) >= SLIP_M:
        found.append("slip")
    return found


def tip_onset(flip: np.ndarray, k: int) -> int:
    """The last tick at or before `k` from which the flip angle stays above TIP_ONSET to `k`
    (k itself when the fall was not a flip)."""
    tipping = np.abs(flip[: k + 1]).max(axis=1) > TIP_ONSET
    if not tipping[k]:
        return k
    calm = np.flatnonzero(~tipping)
    return int(calm[-1]) if calm.size else 0


def _slip(diagnostics: Mapping[str, np.ndarray], signals: Mapping[str, np.ndarray], sl) -> float:
    """The largest horizontal travel of a stance sole on the platform over the window (m)."""
    soles = np.asarray(diagnostics["sole_platform"])[sl]  # (n, 2, 3) in the platform frame
    legs = np.asarray(signals["stance"])[sl]
    single = _single(legs)
    travel = 0.0
    for leg in (0, 1):  # a sole counts while it is a stance sole (L: codes 0, 1, 2; R: 0, 1, 3)
        stance_leg = ~single | (legs == 2 + leg)
        if stance_leg.sum() >= 2:
            xy = soles[stance_leg, leg, :2]
            travel = max(travel, float(np.linalg.norm(xy - xy[0], axis=1).max()))
    return travel


def diagnose(
    signals: Mapping[str, np.ndarray],
    diagnostics: Mapping[str, np.ndarray],
    limits: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    failed: bool,
    dt: float,
) -> dict[str, str]:
    """`fall_phase` and `saturated` (';'-joined) of an episode; empty strings if it stood."""
    if not failed:
        return {"fall_phase": "", "saturated": ""}
    k = len(signals["t"]) - 1
    phase = fall_phase(np.asarray(signals["stance"]), np.asarray(signals["theta_d"]), k, dt)
    found = saturations(signals, diagnostics, *limits, k, dt)
    return {"fall_phase": phase, "saturated": ";".join(found)}


def count(rows: Iterable[Mapping[str, object]]) -> dict[str, dict[str, int]]:
    """Per-cell counts of fall phases and of each saturation among the failed rows."""
    phases: Counter[str] = Counter()
    sats: Counter[str] = Counter()
    for r in rows:
        if r.get("fall_phase"):
            phases[str(r["fall_phase"])] += 1
            sats.update(s for s in str(r.get("saturated", "")).split(";") if s)
    return {
        "fall_phases": {p: phases[p] for p in PHASES if phases[p]},
        "saturations": {s: sats[s] for s in SATURATIONS if sats[s]},
    }
