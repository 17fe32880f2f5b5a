"""Charts of tables: Table 8 success rates as bars with their Wilson intervals, and the
variables each value function uses (Table 7 / Fig. 10) as an actions × variables heat-map."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gss.report.common import FigureResult, new_figure, save, short

if TYPE_CHECKING:
    from gss.learning.model import GssModel

IMPACT_COLOURS = ("#4c72b0", "#dd8452", "#55a868")
MAX_VARIABLES = 40


def table8_chart(rows: list[dict], out_dir: Path, name: str = "table8") -> FigureResult:
    """One panel per preset and motion: a bar per controller and impact, 95% Wilson whiskers;
    dashed lines: the oracle of the Table 5 controllers."""
    groups = list(dict.fromkeys((r["preset"], r["motion"]) for r in rows)) or [("", "")]
    fig = new_figure(13, 0.8 + 2.6 * len(groups))
    axes = fig.subplots(len(groups), 1, squeeze=False)[:, 0]
    bars, oracle = [], []
    for ax, (preset, motion) in zip(axes, groups, strict=True):
        mine = [r for r in rows if (r["preset"], r["motion"]) == (preset, motion)]
        ctrl_rows = [r for r in mine if r["kind"] == "controller"]
        impacts = list(mine[0]["cells"]) if mine else ["none"]
        width = 0.8 / len(impacts)
        for k, imp in enumerate(impacts):
            xs, ys, err = [], [], []
            for x, r in enumerate(ctrl_rows):
                c = r["cells"].get(imp)
                if not c or not c.get("applies") or not c["episodes"] or c.get("only_falls_of"):
                    continue  # a --screen run's others ran on a subset: no bar
                lo, hi = c["ci95"]
                rate = c["success_rate"]
                xs.append(x + (k - (len(impacts) - 1) / 2) * width)
                ys.append(rate)
                err.append((rate - lo, hi - rate))
                bars.append(
                    {
                        "preset": preset,
                        "motion": motion,
                        "controller": r["controller"],
                        "impact": imp,
                        "successes": c["successes"],
                        "episodes": c["episodes"],
                        "rate": rate,
                        "lo": lo,
                        "hi": hi,
                    }
                )
            label = "without impact" if imp == "none" else f"with {imp} impact"
            colour = IMPACT_COLOURS[k % len(IMPACT_COLOURS)]
            if xs:
                yerr = np.array(err).T
                ax.bar(xs, ys, width, yerr=yerr, capsize=2, color=colour, label=label)
            for r in mine:
                c = r["cells"].get(imp)
                if r["kind"] == "oracle" and c:
                    ax.axhline(c["success_rate"], color=colour, ls="--", lw=1)
                    oracle.append(
                        {
                            "preset": preset,
                            "motion": motion,
                            "impact": imp,
                            "rate": c["success_rate"],
                        }
                    )
        ax.set_xticks(
            range(len(ctrl_rows)),
            [short(r["controller"]) for r in ctrl_rows],
            fontsize=8,
            rotation=45 if len(ctrl_rows) > 10 else 0,
        )
        ax.set_xlim(-0.6, max(len(ctrl_rows), 1) - 0.4)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate")
        ax.set_title(f"{motion} — preset {preset}", fontsize=9, loc="left")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper right")
        else:
            ax.text(0.5, 0.5, "no applicable cells", ha="center", transform=ax.transAxes)
    title = "Simulation success rates (Table 8)"
    fig.suptitle(title)
    png, size = save(fig, out_dir, name)
    caption = (
        "Success rate per controller, without and with impact; whiskers: 95% Wilson interval; "
        "dashed: the oracle (seeds some Table 5 controller survived)."
    )
    return FigureResult(
        "table8", name, title, caption, png, size, {"bars": bars, "oracle": oracle, "rows": rows}
    )


def falls_chart(cells: list[dict], out_dir: Path, name: str = "falls") -> FigureResult:
    """Per cell with falls: how many came in each contact phase (left) and what saturated in
    the 0.5 s before the support began to tip (right), from the evaluation's fall diagnosis."""
    from gss.studies.fall_diagnosis import PHASES, SATURATIONS

    mine = [c for c in cells if c.get("fall_phases")]
    labels = [f"{c['controller']} {c['motion']} {c['impact']}" for c in mine]
    phases = [[c["fall_phases"].get(p, 0) for p in PHASES] for c in mine]
    sats = [[c.get("saturations", {}).get(s, 0) for s in SATURATIONS] for c in mine]
    fig = new_figure(13, 1.2 + 0.32 * max(len(mine), 3))
    axes = fig.subplots(1, 2, sharey=True)
    y = np.arange(len(mine))
    for ax, counts, names in ((axes[0], phases, PHASES), (axes[1], sats, SATURATIONS)):
        left = np.zeros(len(mine))
        for k, label in enumerate(names):
            vals = np.array([row[k] for row in counts], float)
            ax.barh(y, vals, left=left, label=label)
            left += vals
        ax.legend(fontsize=7, loc="lower right")
        ax.set_xlabel(
            "falls" if names is PHASES else "falls it came before (a fall may count twice)"
        )
    axes[0].set_yticks(y, labels, fontsize=7)
    axes[0].invert_yaxis()
    axes[0].set_title("contact phase of the fall", fontsize=9, loc="left")
    axes[1].set_title("saturated in the 0.5 s before tipping", fontsize=9, loc="left")
    title = "Why episodes fell"
    fig.suptitle(title)
    png, size = save(fig, out_dir, name)
    caption = (
        "Falls per cell by contact phase (lift-off and touchdown: within 0.3 s of one) and by "
        "what reached its limit before the support began to tip (docs/motions.md)."
    )
    data = {"cells": labels, "phases": phases, "saturations": sats}
    return FigureResult("falls", name, title, caption, png, size, data)


def feature_matrix(
    value_features: dict[str, list[str]], functions: list[str]
) -> tuple[list[str], np.ndarray, Counter[str]]:
    """(functions, variables, 0/1 matrix): variables ordered by how many functions chose them."""
    count = Counter(v for f in functions for v in value_features.get(f, []))
    variables = [v for v, _ in sorted(count.items(), key=lambda kv: (-kv[1], kv[0]))]
    matrix = np.zeros((len(functions), len(variables)), dtype=np.int8)
    col = {v: j for j, v in enumerate(variables)}
    for i, f in enumerate(functions):
        for v in value_features.get(f, []):
            matrix[i, col[v]] = 1
    return variables, matrix, count


def features_figure(model: GssModel, out_dir: Path, name: str = "features") -> FigureResult:
    """Which system variables each learned value function uses (the functions table7 lists)."""
    vf = model.meta.get("value_features", {})
    nb = model.meta.get("value_bases", {})
    functions = [a for a in vf if any(f"{a}@{k}" in nb for k in (1, 2, 3))]
    variables, matrix, count = feature_matrix(vf, functions)
    shown = variables[:MAX_VARIABLES]
    fig = new_figure(max(6.0, 0.28 * len(shown) + 3), max(3.0, 0.26 * len(functions) + 2.2))
    ax = fig.subplots()
    ax.imshow(
        matrix[:, : len(shown)],
        cmap="Blues",
        vmin=0,
        vmax=1,
        aspect="auto",
        interpolation="nearest",
    )
    ax.set_xticks(range(len(shown)), shown, rotation=90, fontsize=7)
    ax.set_yticks(range(len(functions)), functions, fontsize=7)
    ax.set_xlabel("selected system variable (most often selected first)")
    ax.set_ylabel("value function (action)")
    title = "Variables chosen per value function (Table 7, Fig. 10)"
    ax.set_title(title, fontsize=10)
    png, size = save(fig, out_dir, name)
    caption = (
        f"{len(functions)} value functions with bases, {int(matrix.sum())} selections of "
        f"{len(variables)} distinct variables"
        + (f"; the {MAX_VARIABLES} most selected shown" if len(variables) > MAX_VARIABLES else "")
        + "."
    )
    data = {
        "functions": functions,
        "variables": variables,
        "matrix": matrix,
        "counts": dict(count),
        "bases": {f: [nb.get(f"{f}@{k}", 0) for k in (1, 2, 3)] for f in functions},
    }
    return FigureResult("features", name, title, caption, png, size, data)
