"""Figures of single episodes over time: ZMP vs the support zone (Fig. 11/19), joint angles vs
their limits (Fig. 12/16) and which actions the stabilizer switched to (Fig. 14/17).

Each takes (EpisodeRef, Trace) pairs, draws them and returns the arrays it drew.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap

from gss.control.actions import ACTION_NAMES
from gss.report.common import FigureResult, new_figure, save
from gss.report.rundir import EpisodeRef
from gss.studies.traces import Trace
from robot_io.robot_model import JOINT_NAMES, RobotParams, load_params

Pair = tuple[EpisodeRef, Trace]
LEVEL_COLOURS = ("#ffffff", "#4c9be8", "#f0a030", "#d03030")  # inactive, levels 1, 2, 3


def _mark_fall(ax, ref: EpisodeRef) -> None:
    if not math.isnan(ref.failure_time):
        ax.axvline(ref.failure_time, color="k", ls="--", lw=1, label="fall")


def zmp_figure(
    episodes: Sequence[Pair], out_dir: Path, name: str = "zmp", title: str = "ZMP"
) -> FigureResult:
    """ZMP x and y about O_S over time, inside the band of the support zone's extent."""
    n = max(len(episodes), 1)
    fig = new_figure(11, 0.6 + 1.9 * n)
    axes = fig.subplots(n, 2, squeeze=False, sharex="row")
    panels = []
    for row, (ref, tr) in enumerate(episodes):
        for col, axis in enumerate("xy"):
            ax = axes[row, col]
            lo, hi = tr.support_extent[:, 2 * col], tr.support_extent[:, 2 * col + 1]
            ax.fill_between(
                tr.t,
                1e3 * lo,
                1e3 * hi,
                color="#9fd49f",
                alpha=0.5,
                lw=0,
                label="support zone",
                step="mid",
            )
            ax.plot(tr.t, 1e3 * tr.zmp_support[:, col], color="#1f4e9c", lw=1, label=f"ZMP {axis}")
            _mark_fall(ax, ref)
            ax.set_ylabel(f"{axis} (mm)")
            ax.set_title(
                ref.label + ("" if ref.success else f" — fell at {ref.failure_time:.2f} s"),
                fontsize=8,
                loc="left",
            )
            if row == n - 1:
                ax.set_xlabel("t (s)")
            if row == 0:
                ax.legend(fontsize=7, loc="upper right")
        panels.append(
            {
                "episode": ref.label,
                "t": tr.t,
                "zmp": tr.zmp_support,
                "extent": tr.support_extent,
                "failure_time": ref.failure_time,
            }
        )
    if not episodes:
        axes[0, 0].text(0.5, 0.5, "no episodes", ha="center")
    fig.suptitle(title)
    png, size = save(fig, out_dir, name)
    caption = (
        "ZMP relative to the support-zone centre O_S (lines) against the support zone's extent "
        "(band) along x (sagittal) and y (lateral); dashed: the fall."
    )
    return FigureResult(
        "zmp", name, title, caption, png, size, {"panels": panels}, [r for r, _ in episodes]
    )


def joints_figure(
    episode: Pair, out_dir: Path, name: str = "joints", params: RobotParams | None = None
) -> FigureResult:
    """The 12 joint angles (degrees) with their lower/upper limits as horizontal lines."""
    ref, tr = episode
    params = params or load_params()
    lower, upper = np.asarray(params.lower), np.asarray(params.upper)
    idx = [list(params.joint_names).index(j) for j in JOINT_NAMES]
    fig = new_figure(14, 5.2)
    axes = fig.subplots(2, 6, sharex=True)
    for j, jname in enumerate(JOINT_NAMES):
        ax = axes[j // 6, j % 6]
        ax.plot(tr.t, np.degrees(tr.joint_pos[:, j]), color="#1f4e9c", lw=1)
        for lim in (lower[idx[j]], upper[idx[j]]):
            ax.axhline(np.degrees(lim), color="#c03030", lw=1)
        _mark_fall(ax, ref)
        ax.set_title(jname, fontsize=9)
        if j % 6 == 0:
            ax.set_ylabel("angle (°)")
        if j >= 6:
            ax.set_xlabel("t (s)")
    title = f"Joint angles and limits — {ref.label}"
    fig.suptitle(title, fontsize=10)
    png, size = save(fig, out_dir, name)
    data = {
        "episode": ref.label,
        "t": tr.t,
        "joint_pos": tr.joint_pos,
        "names": list(JOINT_NAMES),
        "lower": lower[idx],
        "upper": upper[idx],
        "failure_time": ref.failure_time,
    }
    caption = (
        "Joint angles (°) of both legs; red lines: the joint limits of the robot parameter file; "
        "dashed: the fall."
    )
    return FigureResult("joints", name, title, caption, png, size, data, [ref])


def actions_figure(
    episodes: Sequence[Pair], out_dir: Path, name: str = "actions", title: str = "Actions"
) -> FigureResult:
    """Per episode a raster of the actions ever selected over time, coloured by level 1–3."""
    n = max(len(episodes), 1)
    rows = [np.flatnonzero(tr.active.any(axis=0)) for _, tr in episodes]
    heights = [max(len(r), 1) * 0.22 + 0.9 for r in rows] or [1.0]
    fig = new_figure(11, sum(heights) + 0.6)
    axes = fig.subplots(n, 1, squeeze=False, height_ratios=heights)[:, 0]
    cmap = ListedColormap(LEVEL_COLOURS)
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5, 3.5], cmap.N)
    panels = []
    for ax, (ref, tr), idx in zip(axes, episodes, rows, strict=False):
        level = np.where(tr.active[:, idx] > 0, tr.level[:, idx], 0).astype(int)
        t = tr.t
        edges = np.r_[t[0], 0.5 * (t[1:] + t[:-1]), t[-1]] if len(t) > 1 else np.r_[t, t + 1]
        mesh = ax.pcolormesh(edges, np.arange(len(idx) + 1) - 0.5, level.T, cmap=cmap, norm=norm)
        ax.set_yticks(np.arange(len(idx)), [ACTION_NAMES[i] for i in idx], fontsize=7)
        ax.invert_yaxis()
        _mark_fall(ax, ref)
        ax.set_title(ref.label, fontsize=8, loc="left")
        ax.set_xlabel("t (s)")
        panels.append(
            {
                "episode": ref.label,
                "t": t,
                "actions": [ACTION_NAMES[i] for i in idx],
                "index": idx,
                "level": level,
            }
        )
    if episodes:
        bar = fig.colorbar(mesh, ax=list(axes), ticks=[1, 2, 3], fraction=0.02)
        bar.set_label("formula level")
    else:
        axes[0].text(0.5, 0.5, "no episodes", ha="center")
    fig.suptitle(title)
    png, size = save(fig, out_dir, name)
    caption = (
        "Actions selected over time (only those ever selected); colour: the formula level "
        "(Table 6 parameters) of the selected action; dashed: the fall."
    )
    return FigureResult(
        "actions", name, title, caption, png, size, {"panels": panels}, [r for r, _ in episodes]
    )
