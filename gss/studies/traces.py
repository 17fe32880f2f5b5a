"""Compact per-episode traces: the few signals the verification report plots, for every episode.

A full recording is ~12 MB per 20 s episode; a verification run has hundreds of episodes, so
`gss verify` keeps a trace of each (float32, every `every`-th tick, compressed npz, ~0.1 MB) and
full `.rrd` recordings only for the episodes a figure is drawn from.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gss.episode.run import EpisodeResult

TRACE_VERSION = 1
EVERY = 4  # keep every 4th control tick: 50 Hz


@dataclass
class Trace:
    """One episode's trace; arrays share the first axis (samples at times `t`)."""

    meta: dict[str, Any]
    t: np.ndarray  # s
    zmp_support: np.ndarray  # (n, 2) m, ZMP relative to the support-zone centre O_S
    support_extent: np.ndarray  # (n, 4) m, [x_min, x_max, y_min, y_max] about O_S
    support_margin: np.ndarray  # (n,) m, > 0 inside the support zone
    flip: np.ndarray  # (n, 2) rad, θ_S1 roll, θ_S2 pitch
    platform: np.ndarray  # (n, 4) θ_P1, θ_P2 (rad), their rates (rad/s)
    joint_pos: np.ndarray  # (n, 12) rad
    active: np.ndarray  # (n, 35) int8, 1 where the action is selected
    level: np.ndarray  # (n, 35) int8, the formula level (1–3) of a selected action, else 0
    stance: np.ndarray  # (n,) int8, gss.control.targets.stance_code

    ARRAYS = (
        "t",
        "zmp_support",
        "support_extent",
        "support_margin",
        "flip",
        "platform",
        "joint_pos",
        "active",
        "level",
        "stance",
    )

    @property
    def failure_time(self) -> float:
        ft = self.meta.get("failure_time")
        return float("nan") if ft is None else float(ft)


def episode_trace(result: EpisodeResult, every: int = EVERY) -> Trace:
    """The trace of a finished episode; the last tick (a fall, or the end) is always kept."""
    s = result.signals
    n = len(s["t"])
    idx = np.unique(np.r_[np.arange(0, n, every), n - 1])
    f4 = np.float32
    pose, vel = np.asarray(s["platform_pose"]), np.asarray(s["platform_vel"])
    ft = result.failure_time
    meta = {
        "trace_version": TRACE_VERSION,
        "controller": result.spec.controller,
        "motion": result.spec.motion,
        "preset": result.spec.preset,
        "impact": result.spec.impact or "none",
        "seed": result.spec.seed,
        "duration": result.spec.duration,
        "success": bool(result.success),
        "failure_time": None if math.isnan(ft) else float(ft),
        "failure_reason": result.failure_reason,
    }
    return Trace(
        meta=meta,
        t=np.asarray(s["t"])[idx].astype(np.float64),
        zmp_support=np.asarray(s["zmp_support"])[idx].astype(f4),
        support_extent=np.asarray(s["support_extent"])[idx].astype(f4),
        support_margin=np.asarray(s["support_margin"])[idx].astype(f4),
        flip=np.asarray(s["flip"])[idx].astype(f4),
        platform=np.c_[pose[idx, 3:5], vel[idx, 3:5]].astype(f4),
        joint_pos=np.asarray(s["joint_pos"])[idx].astype(f4),
        active=np.asarray(s["active"])[idx].astype(np.int8),
        level=(np.asarray(s["level"]) * (np.asarray(s["active"]) > 0))[idx].astype(np.int8),
        stance=np.asarray(s["stance"])[idx].astype(np.int8),
    )


def save_trace(path: str | Path, trace: Trace) -> Path:
    """Write atomically (a half-written trace never looks finished)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    arrays = {name: getattr(trace, name) for name in Trace.ARRAYS}
    np.savez_compressed(tmp, meta=np.array(json.dumps(trace.meta)), **arrays)
    tmp.replace(path)
    return path


def load_trace(path: str | Path) -> Trace:
    """Read a trace; a file that is not one (or is truncated) raises ValueError naming it."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            if fh.read(4) != b"PK\x03\x04":  # every npz is a zip archive
                raise ValueError("not an npz archive")
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {name: z[name] for name in Trace.ARRAYS}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path}: not a readable trace ({err})") from err
    if meta.get("trace_version") != TRACE_VERSION:
        raise ValueError(f"{path}: trace version {meta.get('trace_version')}, want {TRACE_VERSION}")
    n = len(arrays["t"])
    if any(len(a) != n for a in arrays.values()):
        raise ValueError(f"{path}: arrays of different lengths")
    return Trace(meta=meta, **arrays)


def survives(trace: Trace, horizon: float) -> np.ndarray:
    """Per sample: True when the episode does not fail within `horizon` s after it.

    The label behind a success-rate map over states (Fig. 15): a state is recovered from when
    no fall follows within the horizon.
    """
    ft = trace.failure_time
    if math.isnan(ft):
        return np.ones(len(trace.t), dtype=bool)
    return trace.t + horizon < ft


def windows(trace: Trace, window: float) -> list[dict[str, Any]]:
    """The episode cut into consecutive `window`-second stability windows (Section 6.2).

    A window is unstable when the episode fails inside it (Eq. 19), stable when it reaches its
    end; windows after a fall are not counted. Each window's point in the platform's phase
    space is the platform state at its end, or at the fall for an unstable one.
    """
    ft = trace.failure_time
    end = trace.t[-1]
    rows = []
    k = 0
    while (k + 1) * window <= end + 1e-9 or (not math.isnan(ft) and k * window < ft):
        t0, t1 = k * window, (k + 1) * window
        if not math.isnan(ft) and ft < t0:
            break
        stable = math.isnan(ft) or ft > t1
        at = t1 if stable else ft
        i = int(np.clip(np.searchsorted(trace.t, at - 1e-9), 0, len(trace.t) - 1))
        p = [float(v) for v in trace.platform[i]]
        rows.append(
            {
                "window": k,
                "t0": round(t0, 6),
                "t1": round(t1, 6),
                "stable": bool(stable),
                "theta_p1": p[0],
                "theta_p2": p[1],
                "dtheta_p1": p[2],
                "dtheta_p2": p[3],
            }
        )
        k += 1
    return rows


def map_samples(trace: Trace, horizon: float) -> np.ndarray:
    """Per sample: whether it belongs on a success-rate map over states (Fig. 15).

    Its outcome over the next `horizon` s must be known — a fall follows, or the episode ran
    on for the whole horizon (a survivor's last `horizon` s are censored) — and in an episode
    that reaches single support only its single-support samples count (the map is of that
    stance; the double-stance start has a different support zone).
    """
    ft = trace.failure_time
    if math.isnan(ft):
        end = max(float(trace.t[-1]), float(trace.meta.get("duration") or 0.0))
        known = trace.t + horizon <= end + 1e-9
    else:
        known = np.ones(len(trace.t), dtype=bool)
    single = trace.stance >= 2  # gss.control.targets.STANCES: codes 2, 3 are single support
    return known & single if single.any() else known
