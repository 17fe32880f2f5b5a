"""`gss report`: every table and figure shows exactly the run directory's numbers, the PNGs are
real images, every rerun view verifies, and damaged or missing parts are reported, not fatal.

The run directory is built here from a few real short episodes (traces, summaries, windows, a
recording) in the layout `gss verify` writes; known answers use synthetic traces.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from gss.catalog import CONTROLLER_NAMES
from gss.cli import main
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel, default_model_path
from gss.recording.repair import verify
from gss.recording.viewer import has_blueprint
from gss.report import build_report, tables
from gss.report.maps import success_map_figure, success_rate_map
from gss.report.rundir import EpisodeRef, load_run
from gss.report.select import map_source
from gss.studies.evaluate import oracle_cells, paired_cells, wilson
from gss.studies.traces import (
    TRACE_VERSION,
    Trace,
    episode_trace,
    load_trace,
    save_trace,
    survives,
    windows,
)
from robot_io.robot_model import load_params

WINDOW = 1.0  # s: the episodes here are 2–3 s long
PRESET, FALL_PRESET = "table9-row2", "table9-row4"
# (controller, motion, preset, impact, seeds, duration)
SIM = [
    ("gss", "single", PRESET, "platform", (1000, 1001), 2.0),
    ("TB2", "single", PRESET, "platform", (1000, 1001), 2.0),
    ("TC1", "single", PRESET, "platform", (1000, 1001), 2.0),
    ("TB2", "stepping", PRESET, "none", (1000,), 2.0),
    ("fixed", "single", FALL_PRESET, "platform", (1000,), 3.0),  # falls at about 2.7 s
]
RECORDED = ("gss", "single", "platform", 1000)


def _rel(ctrl, motion, impact, seed, kind, ext):
    return Path(kind) / motion / impact / ctrl / f"episode_{seed:06d}.{ext}"


def _summary(rows: list[dict], cells: list[tuple]) -> dict:
    """summary.json in gss.studies.evaluate's format, from episode rows."""
    out = []
    for ctrl, motion, preset, impact, applies in cells:
        mine = [
            r
            for r in rows
            if (r["controller"], r["motion"], r["preset"], r["impact"])
            == (ctrl, motion, preset, impact)
        ]
        entry = {"controller": ctrl, "motion": motion, "preset": preset, "impact": impact}
        if applies:
            k = sum(r["success"] for r in mine)
            entry.update(
                applies=True,
                episodes=len(mine),
                successes=k,
                success_rate=k / len(mine),
                ci95=list(wilson(k, len(mine))),
            )
        else:
            entry.update(applies=False, episodes=0, successes=0, success_rate=None, ci95=None)
        out.append(entry)
    return {
        "episodes_per_cell": 2,
        "seed": 1000,
        "duration": 2.0,
        "cells": out,
        "oracle": oracle_cells(rows),
        "paired": paired_cells(rows),
    }


def _write_part(part: Path, results: list, recorded: tuple | None, window: bool) -> None:
    rows, win_rows = [], []
    for res in results:
        sp = res.spec
        imp = sp.impact or "none"
        tr = episode_trace(res)
        save_trace(part / _rel(sp.controller, sp.motion, imp, sp.seed, "traces", "npz"), tr)
        if recorded == (sp.controller, sp.motion, imp, sp.seed):
            res.save(
                (part / _rel(sp.controller, sp.motion, imp, sp.seed, "recordings", "rrd")).parent
            )
        rows.append(
            {
                "controller": sp.controller,
                "motion": sp.motion,
                "preset": sp.preset,
                "impact": imp,
                "seed": sp.seed,
                "success": res.success,
                "failure_time": "" if res.success else round(res.failure_time, 3),
                "failure_reason": res.failure_reason,
                "wall_s": 1.0,
            }
        )
        for w in windows(tr, WINDOW):
            win_rows.append(
                {
                    "controller": sp.controller,
                    "motion": sp.motion,
                    "preset": sp.preset,
                    "impact": imp,
                    "seed": sp.seed,
                    **w,
                }
            )
    cells = list(
        dict.fromkeys((r["controller"], r["motion"], r["preset"], r["impact"], True) for r in rows)
    )
    cells.append(("FB1", "double", PRESET, "none", False))  # a cell that does not apply
    (part / "summary.json").write_text(json.dumps(_summary(rows, cells), indent=2))
    with (part / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    if window:
        with (part / "windows.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(win_rows[0]))
            writer.writeheader()
            writer.writerows(win_rows)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("verify_run")
    results = [
        run_episode(
            EpisodeSpec(
                preset,
                seed,
                dur,
                None if imp == "none" else imp,
                False,
                True,
                ctrl,
                motion,
            ),
            estimate=ctrl == "gss",
        )
        for ctrl, motion, preset, imp, seeds, dur in SIM
        for seed in seeds
    ]
    assert any(not r.success for r in results)  # the fixture needs a fall
    _write_part(root / "simulation", results, RECORDED, window=False)
    exp = [r for r in results if r.spec.motion == "single"]  # reused as the experiment part
    _write_part(root / "experiment", exp, None, window=True)
    rec = _rel(*RECORDED, "recordings", "rrd")
    verify_json = {
        "version": 1,
        "model": str(default_model_path()),
        "simulation": {"preset": PRESET, "episodes": 2, "seed": 1000, "duration": 2.0},
        "experiment": {"presets": {"single": PRESET}, "episodes": 2, "window": WINDOW},
        "recorded": [str(Path("simulation") / rec)],
    }
    (root / "verify.json").write_text(json.dumps(verify_json))
    (root / "headroom-single-impact").mkdir()
    (root / "headroom-single-impact" / "summary.json").write_text(json.dumps(HEADROOM))
    return root


# A `gss headroom --policy` run's summary on the fixture's learned cell (figures made up)
HEADROOM = {
    "settings": {
        "controller": "TC1",
        "motion": "single",
        "preset": PRESET,
        "impact": "platform",
        "seed": 1000,
        "futures": 8,
        "min_gain": 1.0,
        "rule": "rescue",
    },
    "branch_points": 40,
    "episodes": 10,
    "better_share": 0.1,
    "better_share_corrected": 0.05,
    "mean_gain": 12.5,
    "risky_share": 0.3,
    "policy_success": 8,
    "base_success": 7,
    "policy_vs_base": {
        "difference": 0.1,
        "low": 0.0,
        "high": 0.3,
        "a_wins": 1,
        "b_wins": 0,
        "p_value": 1.0,
    },
    "policy_switches": 2,
}


@pytest.fixture(scope="module")
def report(run_dir):
    return build_report(run_dir, episodes_per_motion=2)


def _trace(run_dir: Path, part: str, ctrl, motion, impact, seed) -> Trace:
    return load_trace(run_dir / part / _rel(ctrl, motion, impact, seed, "traces", "npz"))


def _synthetic(zmp_mm: np.ndarray, survive: bool, seed: int, controller: str = "gss") -> Trace:
    """A 2.5 s trace with the given ZMP samples; a failing one falls right after its last
    sample, so none of its samples survives the next 3 s."""
    n = len(zmp_mm)
    t = np.linspace(0.0, 2.5, n)
    meta = {
        "trace_version": TRACE_VERSION,
        "controller": controller,
        "motion": "single",
        "preset": PRESET,
        "impact": "platform",
        "seed": seed,
        "duration": float(t[-1]) + (3.0 if survive else 0.0),  # a survivor ran on past the horizon
        "success": survive,
        "failure_time": None if survive else float(t[-1] + 0.01),
        "failure_reason": "" if survive else "flip angle over 45 deg",
    }
    f4 = np.float32
    rng = np.random.default_rng(seed)
    return Trace(
        meta,
        t,
        (zmp_mm / 1e3).astype(f4),
        np.tile(np.array([-0.04, 0.04, -0.02, 0.02], f4), (n, 1)),
        np.zeros(n, f4),
        rng.normal(0, 0.05, (n, 2)).astype(f4),
        np.zeros((n, 4), f4),
        np.zeros((n, 12), f4),
        np.zeros((n, 35), np.int8),
        np.zeros((n, 35), np.int8),
        np.full(n, 2, np.int8),
    )


def _view_scalars(path: Path, entity: str) -> np.ndarray:
    import rerun as rr

    out = []
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") == entity and not chunk.is_static:
            col = chunk.to_record_batch().column("Scalars:scalars")
            out += [v[0] for v in col.to_pylist()]
    return np.array(out)


# ---------------------------------------------------------------------------- tables


def test_table8_rows_are_the_summary_counts(run_dir, report):
    summary = json.loads((run_dir / "simulation" / "summary.json").read_text())
    rows = report.tables["table8"]
    cells = {(c["preset"], c["motion"], c["controller"], c["impact"]): c for c in summary["cells"]}
    ctrl_rows = [r for r in rows if r["kind"] == "controller"]
    assert {(r["preset"], r["motion"], r["controller"]) for r in ctrl_rows} == {
        k[:3] for k in cells
    }
    for r in ctrl_rows:
        for imp, c in r["cells"].items():
            assert c == cells.get((r["preset"], r["motion"], r["controller"], imp))
    # best (max): the best Table 5 controller per column; gss and fixed never count
    for r in (r for r in rows if r["kind"] == "best"):
        for imp, c in r["cells"].items():
            cand = [
                v
                for (p, m, ctrl, i), v in cells.items()
                if (p, m, i) == (r["preset"], r["motion"], imp)
                and ctrl in CONTROLLER_NAMES
                and v["applies"]
            ]
            if cand:
                assert c["success_rate"] == max(v["success_rate"] for v in cand)
                assert c["controller"] in CONTROLLER_NAMES
            else:
                assert c is None
    (orc,) = [r for r in rows if r["kind"] == "oracle"]
    (o,) = summary["oracle"]
    assert orc["cells"]["platform"]["successes"] == o["successes"] == 2
    md = (run_dir / "report" / "report.md").read_text()
    assert "| single | `gss` | – | 2/2 100.0% [34–100] |" in md
    assert "| double | `FB1` | n/a |" in md and "0/1 0.0% [0–79]" in md  # the fall
    bars = report.figures["table8"].data["bars"]
    assert len(bars) == sum(1 for c in summary["cells"] if c["applies"])
    for b in bars:
        c = cells[(b["preset"], b["motion"], b["controller"], b["impact"])]
        assert (b["successes"], b["episodes"], b["rate"]) == (
            c["successes"],
            c["episodes"],
            c["success_rate"],
        )
        assert [b["lo"], b["hi"]] == c["ci95"]


def test_table8_section_pairs_the_learned_stabilizer_with_the_best_controller(report):
    text = report.sections["table8"]
    assert "Paired on the same seeds" in text
    row = next(line for line in text.splitlines() if line.endswith(" |") and " of 2 |" in line)
    assert row.startswith("| single |") and "gss" in row
    assert "| TB2 (tied: TC1) |" in row  # both stood on both seeds; TB2 was run first


def test_table8_section_compares_each_learned_cell_with_best_oracle_and_ceiling(report):
    text = report.sections["table8"]
    rows = report.tables["comparison"]
    assert [(r["motion"], r["impact"], r["controller"]) for r in rows] == [
        ("single", "platform", "gss")
    ]
    r = rows[0]
    assert r["best"]["controller"] == "TB2" and r["tied"] == ["TC1"]
    assert r["oracle"]["episodes"] == 2 and r["ceiling"]["seeds"] == [1000, 1009]
    line = next(x for x in text.splitlines() if "against TC1 7/10" in x)
    assert line.startswith("| single | table9-row2 | platform | `gss` ")
    assert (
        "| 8/10 against TC1 7/10: +10.0 [+0.0, +30.0], 1 won / 0 lost (seeds 1000–1009) |" in line
    )


def test_comparison_by_hand_ceiling_only_where_a_policy_run_matches_the_cell():
    cell = {"applies": True, "episodes": 100, "ci95": [0.5, 0.7]}
    summary = {
        "cells": [
            {
                **cell,
                "controller": c,
                "motion": "stepping",
                "preset": "sim-tilt",
                "impact": "none",
                "successes": k,
                "success_rate": k / 100,
            }
            for c, k in (("gss", 81), ("TC1", 83))
        ],
        "oracle": [
            {
                **cell,
                "motion": "stepping",
                "preset": "sim-tilt",
                "impact": "none",
                "successes": 90,
                "success_rate": 0.9,
            }
        ],
        "paired": [
            {
                "motion": "stepping",
                "preset": "sim-tilt",
                "impact": "none",
                "controller": c,
                "against": "TC1",
                "episodes": 100,
                "won": w,
                "lost": ll,
                "difference": d,
                "ci95": [d - 0.03, d + 0.03],
                "p_value": 0.5,
            }
            for c, w, ll, d in (("gss", 0, 2, -0.02), ("oracle", 7, 0, 0.07))
        ],
    }
    other = {**HEADROOM, "settings": {**HEADROOM["settings"], "motion": "double"}}
    stepping = {
        **HEADROOM,
        "settings": {
            **HEADROOM["settings"],
            "motion": "stepping",
            "preset": "sim-tilt",
            "impact": "none",
        },
    }
    assert tables.comparison_rows(summary, [other, stepping])[0]["ceiling"]["policy"] == [8, 10]
    no_policy = {k: v for k, v in stepping.items() if k != "policy_success"}
    rows = tables.comparison_rows(summary, [other, no_policy])
    assert len(rows) == 1 and rows[0]["ceiling"] is None  # the oracle's pairing is not a row
    md = tables.comparison_markdown(rows)
    assert (
        "| stepping | sim-tilt | none | `gss` 81/100 81.0% [50–70] | TC1 83/100 83.0% [50–70] |"
        in md
    )
    assert "| 90/100 90.0% [50–70] | -2.0 [-5.0, +1.0] (0 / 2, p = 0.5) | not run |" in md
    bigger = {**stepping, "episodes": 100, "policy_success": 89, "base_success": 83}
    assert tables.comparison_rows(summary, [stepping, bigger])[0]["ceiling"]["policy"] == [89, 100]
    assert tables.comparison_markdown([]) == ""


def test_paired_and_headroom_markdown_by_hand():
    paired = [
        {
            "motion": "double",
            "preset": "sim-tilt",
            "impact": "platform",
            "controller": "gss",
            "against": "TC1",
            "episodes": 100,
            "won": 9,
            "lost": 4,
            "difference": 0.05,
            "ci95": [-0.02, 0.12],
            "p_value": 0.267,
        }
    ]
    md = tables.paired_markdown(paired)
    assert "| +5.0 [-2.0, +12.0] | 9 / 4 of 100 | 0.267 |" in md
    assert "| gss | TC1 | +5.0" in md  # no `tied`: an older summary
    assert "| gss | TC1 (tied: TE1, TB1) | +5.0" in tables.paired_markdown(
        [{**paired[0], "tied": ["TE1", "TB1"]}]
    )
    assert tables.paired_markdown([]) == ""
    # an older summary on another cell: no rule, no switch count, the interval only
    settings = {k: v for k, v in HEADROOM["settings"].items() if k not in ("seed", "rule")}
    summary = {k: v for k, v in HEADROOM.items() if k != "policy_switches"}
    summary["settings"] = {**settings, "motion": "double", "preset": "sim-tilt"}
    summary["policy_vs_base"] = {"difference": 0.1, "low": -0.1, "high": 0.3}
    md = tables.headroom_markdown(summary)
    assert "40 branch points on 10 seeds" in md and "10.0 % of the states" in md
    assert "significantly more" not in md  # older still: no rescue share
    summary["rescue_share"] = 0.05
    assert "than the base at 5.0 % of the states\n" in tables.headroom_markdown(summary)
    rescue = {"seed": 1004, "tick": 700, "futures": 8, "base_stood": 3, "rescuers": {"TB1": 8}}
    summary["rescue_states"] = [rescue] * 9
    md = tables.headroom_markdown(summary)
    assert "of the states: 1004 at 3.5 s (TB1 8 of 8, the base 3); 1004" in md
    assert md.count("1004 at 3.5 s") == 8 and "the base 3) and 1 more\n" in md
    assert "falls of the base" not in md
    summary["falls_with_rescue"] = {"falls": 3, "seeds": [1004]}
    assert "- falls of the base with such a state: 1 of 3" in tables.headroom_markdown(summary)
    assert "improved policy 8/10 against the base's 7/10: +10.0 points [-10.0, +30.0]" in md
    summary["settings"]["rule"] = "rescue"
    summary["policy_switches"] = 3
    summary["policy_vs_base"].update(a_wins=2, b_wins=1, p_value=1.0)
    assert (
        "improved policy (rule rescue) 8/10 against the base's 7/10: +10.0 points [-10.0, +30.0]"
        " (2 won, 1 lost, McNemar p = 1; 3 switches)" in tables.headroom_markdown(summary)
    )


def test_table8_best_is_over_table5_controllers_only():
    from gss.report.tables import table8_markdown, table8_rows

    def cell(ctrl, imp, k, n=4):
        return {
            "controller": ctrl,
            "motion": "double",
            "preset": "p",
            "impact": imp,
            "applies": True,
            "episodes": n,
            "successes": k,
            "success_rate": k / n,
            "ci95": list(wilson(k, n)),
        }

    summary = {
        "cells": [
            cell("gss", "none", 4),
            cell("TC1", "none", 1),
            cell("TB2", "none", 3),
            cell("fixed", "none", 4),
            cell("gss", "platform", 2),
            cell("TC1", "platform", 0),
            cell("TB2", "platform", 0),
        ],
        "oracle": [
            {
                "motion": "double",
                "preset": "p",
                "impact": "none",
                "episodes": 4,
                "successes": 3,
                "success_rate": 0.75,
                "ci95": list(wilson(3, 4)),
            }
        ],
    }
    rows = table8_rows(summary)
    best = next(r for r in rows if r["kind"] == "best")
    assert best["cells"]["none"]["controller"] == "TB2"  # not gss, not fixed
    assert best["cells"]["platform"]["successes"] == 0
    md = table8_markdown(rows)
    assert "| double | **best (max)** | TB2 3/4 75.0% [" in md and "none (0%)" in md
    assert "| double | *oracle* | 3/4 75.0% [" in md
    assert "| double | `gss` | 4/4 100.0% [" in md and "2/4 50.0% [" in md


def test_table9_counts_episodes_and_windows(run_dir, report):
    t9 = report.tables["table9"]
    summary = json.loads((run_dir / "experiment" / "summary.json").read_text())
    for c in summary["cells"]:
        if c["applies"]:
            assert t9["episodes"][(c["controller"], c["motion"], c["impact"])] == (
                c["successes"],
                c["episodes"],
            )
    rows = list(csv.DictReader((run_dir / "experiment" / "windows.csv").open()))
    total = Counter((r["controller"], r["motion"], r["impact"]) for r in rows)
    stable = Counter(
        (r["controller"], r["motion"], r["impact"]) for r in rows if r["stable"] == "True"
    )
    assert t9["windows"] == {k: (stable[k], n) for k, n in total.items()}
    fixed = t9["windows"][("fixed", "single", "platform")]
    assert fixed[0] < fixed[1]  # the fall's window is unstable
    md = (run_dir / "report" / "report.md").read_text()
    assert f"| `fixed` | platform | {fixed[0]}/{fixed[1]} (" in md


# ---------------------------------------------------------------------------- episode figures


def test_zmp_figure_plots_the_traces_and_prefers_gss(run_dir, report):
    fig = report.figures["zmp_simulation"]
    assert fig.data["panels"]
    for p, ref in zip(fig.data["panels"], fig.episodes, strict=True):
        tr = _trace(run_dir, "simulation", ref.controller, ref.motion, ref.impact, ref.seed)
        assert np.array_equal(p["t"], tr.t)
        assert np.array_equal(p["zmp"][:, 0], tr.zmp_support[:, 0])
        assert np.array_equal(p["zmp"], tr.zmp_support)
        assert np.array_equal(p["extent"], tr.support_extent)
    single = [r for r in fig.episodes if r.motion == "single"]
    assert [r.controller for r in single] == ["gss", "gss"] and single[0].seed == 1000
    assert len(fig.episodes) <= 2 * 2  # two per motion, two motions
    md = (run_dir / "report" / "report.md").read_text()
    rec = _rel(*RECORDED, "recordings", "rrd")
    assert f"`gss view ../simulation/{rec}`" in md  # the recorded episode opens in rerun
    # its view holds the plotted numbers
    zmp_x = _view_scalars(fig.view, "zmp/0/x/zmp")
    assert np.allclose(zmp_x, 1e3 * fig.data["panels"][0]["zmp"][:, 0])


def test_zmp_figure_marks_the_fall(run_dir, tmp_path):
    from gss.report.figures import zmp_figure

    tr = _trace(run_dir, "simulation", "fixed", "single", "platform", 1000)
    ref = EpisodeRef.from_trace(tr)
    fig = zmp_figure([(ref, tr)], tmp_path)
    (p,) = fig.data["panels"]
    assert not ref.success and math.isclose(p["failure_time"], tr.meta["failure_time"])
    assert p["failure_time"] == pytest.approx(tr.t[-1], abs=0.01)  # the trace ends at the fall


def test_joints_figure_uses_stepping_and_the_parameter_file_limits(run_dir, report):
    fig = report.figures["joints"]
    (ref,) = fig.episodes
    assert ref.motion == "stepping"
    tr = _trace(run_dir, "simulation", ref.controller, ref.motion, ref.impact, ref.seed)
    assert np.array_equal(fig.data["joint_pos"], tr.joint_pos)
    params = load_params()
    assert np.array_equal(fig.data["lower"], params.lower)
    assert np.array_equal(fig.data["upper"], params.upper)
    assert np.allclose(_view_scalars(fig.view, "joints/L_knee/upper"), np.degrees(params.upper[3]))


def test_actions_figure_shows_only_active_actions_with_their_levels(run_dir, report):
    fig = report.figures["actions"]
    by_motion = {r.motion: r for r in fig.episodes}
    assert by_motion["single"].controller == "gss"  # gss where there is one
    assert by_motion["single"].impact == "platform"
    assert by_motion["stepping"].controller == "TB2"  # none: said in the caption
    assert "No gss episode for stepping" in fig.caption
    for p, ref in zip(fig.data["panels"], fig.episodes, strict=True):
        tr = _trace(run_dir, "simulation", ref.controller, ref.motion, ref.impact, ref.seed)
        idx = np.flatnonzero(tr.active.any(axis=0))
        assert len(idx) > 0 and np.array_equal(p["index"], idx)
        assert np.array_equal(p["level"], tr.level[:, idx])
        assert set(np.unique(p["level"])) <= {0, 1, 2, 3}


# ---------------------------------------------------------------------------- maps


def test_kernel_rate_equals_the_weighted_mean_it_defines():
    rng = np.random.default_rng(1)
    pts = rng.normal(0, 0.01, (300, 2))
    ok = rng.random(300) < 0.6
    gx, gy = np.linspace(-0.02, 0.02, 7), np.linspace(-0.015, 0.015, 5)
    rate, weight = success_rate_map(pts, ok, 0.005, gx, gy, chunk=64)  # several chunks
    for i, y in enumerate(gy):
        for j, x in enumerate(gx):
            w = np.exp(-0.5 * ((pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2) / 0.005**2)
            assert weight[i, j] == pytest.approx(w.sum())
            assert rate[i, j] == pytest.approx((w * ok).sum() / w.sum())


def test_success_map_80_percent_contour_lies_just_inside_the_zone_edge(tmp_path):
    """Inside the zone (±40 × ±20 mm) every sample survives, outside none: at a straight edge
    the rate is Φ(d/σ), so the 80% contour runs 0.84 σ inside the edge."""
    x, y = np.meshgrid(np.arange(-70.0, 71.0), np.arange(-50.0, 51.0))
    xy = np.c_[x.ravel(), y.ravel()]
    inside = (np.abs(xy[:, 0]) <= 40) & (np.abs(xy[:, 1]) <= 20)
    trs = [_synthetic(xy[inside], True, 1), _synthetic(xy[~inside], False, 2)]
    fig = success_map_figure([(EpisodeRef.from_trace(t), t) for t in trs], tmp_path, "test")
    m = fig.data["zmp_map"]
    assert np.array_equal(fig.data["survives"], np.r_[survives(trs[0], 3), survives(trs[1], 3)])
    assert fig.data["survives"].sum() == inside.sum() and not survives(trs[1], 3).any()
    assert np.allclose(fig.data["zone"], [-0.04, 0.04, -0.02, 0.02])
    edge_x, edge_y = 0.0405, 0.0205  # half-way to the first failing sample column / row
    inset = 0.8416 * 0.005  # Φ⁻¹(0.8) σ
    seg = np.concatenate(m["contours"][0.8])
    right = seg[(np.abs(seg[:, 1]) < 0.005) & (seg[:, 0] > 0)]
    top = seg[(np.abs(seg[:, 0]) < 0.01) & (seg[:, 1] > 0)]
    assert len(right) and len(top)
    assert np.allclose(right[:, 0], edge_x - inset, atol=0.001)
    assert np.allclose(top[:, 1], edge_y - inset, atol=0.001)
    i0, j0 = np.argmin(np.abs(m["gy"])), np.argmin(np.abs(m["gx"]))
    assert m["rate"][i0, j0] == pytest.approx(1.0, abs=1e-3)  # 4.1 σ from the y edges
    assert np.nanmax(m["rate"][:, np.abs(m["gx"]) > 0.06]) < 0.01
    assert 0.6 < fig.data["area80_ratio"] < 0.85  # rounded corners, 0.84 σ inset
    img = imread(fig.png)
    assert img.shape[:2] == fig.size[::-1] and img.var() > 0


def test_map_source_falls_back_and_says_so():
    def ref(ctrl, motion, impact):
        return EpisodeRef("simulation", ctrl, motion, impact, 1)

    refs = [
        ref("gss:/m.npz?omega=0.1", "single", "platform"),
        ref("gss", "double", "none"),
        ref("TB2", "single", "platform"),
    ]
    chosen, text = map_source(refs)
    assert [r.controller for r in chosen] == ["gss:/m.npz?omega=0.1"]
    assert "gss, single-leg stance with impact" in text
    chosen, text = map_source(refs[1:])
    assert [r.controller for r in chosen] == ["gss"] and "no single-leg" in text
    chosen, text = map_source(refs[2:])
    assert [r.controller for r in chosen] == ["TB2"] and "no gss episodes: TB2" in text


def test_phase_figure_plots_the_windows(run_dir, report, tmp_path):
    from gss.report.maps import phase_figure

    rows = list(csv.DictReader((run_dir / "experiment" / "windows.csv").open()))
    fig = report.figures["phase"]
    gss_rows = [r for r in rows if r["controller"] == "gss"]
    p = fig.data["panels"]["single"]
    assert np.array_equal(p["theta_p1"], [float(r["theta_p1"]) for r in gss_rows])
    assert np.array_equal(p["dtheta_p2"], [float(r["dtheta_p2"]) for r in gss_rows])
    assert p["stable"].all() and len(p["stable"]) == len(gss_rows)
    run = load_run(run_dir)
    everything = run.parts["experiment"].windows
    fig = phase_figure(everything, tmp_path, "all")
    p = fig.data["panels"]["single"]
    assert np.array_equal(p["stable"], [r["stable"] == "True" for r in rows])
    # the unstable point is the platform state at the fall
    tr = _trace(run_dir, "experiment", "fixed", "single", "platform", 1000)
    (k,) = np.flatnonzero(~p["stable"])
    i = np.searchsorted(tr.t, tr.failure_time - 1e-9)
    assert np.allclose([p["theta_p1"][k], p["dtheta_p2"][k]], tr.platform[i, [0, 3]])


def test_features_heatmap_matches_the_model(report, run_dir):
    fig = report.figures["features"]
    model = GssModel.load(default_model_path())
    vf = model.meta["value_features"]
    assert "joint_L_knee" not in fig.data["functions"]  # no bases: not a learned function
    for i, f in enumerate(fig.data["functions"]):
        chosen = {v for j, v in enumerate(fig.data["variables"]) if fig.data["matrix"][i, j]}
        assert chosen == set(vf[f])
    md = (run_dir / "report" / "report.md").read_text()
    from gss.learning.train import table7

    com_x = next(line for line in table7(model).splitlines() if line.startswith("com_x "))
    assert "selected state variables" in md and com_x in md  # the model's own Table 7 row


# ---------------------------------------------------------------------------- files


def test_every_png_is_an_image_and_every_view_verifies(report):
    assert set(report.figures) == {
        "table8",
        "zmp_simulation",
        "zmp_experiment",
        "joints",
        "actions",
        "success_map",
        "phase",
        "features",
    }
    for fig in report.figures.values():
        img = imread(fig.png)
        assert img.shape[:2] == (fig.size[1], fig.size[0]), fig.name
        assert img[..., :3].var() > 0, fig.name
        check = verify(fig.view)
        assert check.ok, (fig.name, check.output)
        assert has_blueprint(fig.view)  # `gss view` opens it in its own layout
    assert not report.problems


def test_damaged_run_is_reported_not_fatal(run_dir, tmp_path):
    root = tmp_path / "run"
    shutil.copytree(run_dir, root, ignore=shutil.ignore_patterns("report*"))
    shutil.rmtree(root / "experiment")
    shutil.rmtree(root / "simulation" / "recordings")
    traces = root / "simulation" / "traces"
    garbage = traces / "single" / "platform" / "TB2" / "episode_001099.npz"
    garbage.write_bytes(b"not a trace at all")
    cut = traces / "single" / "platform" / "TC1" / "episode_001001.npz"
    cut.write_bytes(cut.read_bytes()[:500])
    (root / "simulation" / "summary.json").write_text('{"cells": [')
    report = build_report(root)
    probs = "\n".join(report.problems)
    for name in (
        "single/platform/TB2/episode_001099.npz",
        "TC1/episode_001001.npz",
        "simulation/summary.json",
        "episode_001000.rrd",
    ):
        assert name in probs, name
    assert "1 episodes have no trace: TC1 single platform seed 1001" in probs
    md = report.path.read_text()
    assert "episode_001099.npz" in md and "not a readable trace" in md
    assert "No readable simulation/summary.json" in report.sections["table8"]
    assert "No experiment part" in report.sections["table9"]
    assert "No experiment part" in report.sections["phase"]
    assert "gss view ../simulation" not in md  # no recordings left
    zmp = report.figures["zmp_simulation"]
    assert zmp.data["panels"] and all(r.seed != 1099 for r in zmp.episodes)
    assert "failed" not in probs  # no section crashed
    for fig in report.figures.values():
        assert verify(fig.view).ok


def test_a_malformed_headroom_summary_is_a_problem_and_the_others_still_count(run_dir, tmp_path):
    from gss.report.build import _Builder

    root = tmp_path / "run"
    shutil.copytree(run_dir, root, ignore=shutil.ignore_patterns("report*"))
    for name, text in (
        ("headroom-cut", '{"settings": '),
        ("headroom-partial", '{"policy_success": 3}'),
    ):
        (root / name).mkdir()
        (root / name / "summary.json").write_text(text)
    run = load_run(root)
    text = _Builder(run, tmp_path / "out", 2).table8()
    probs = "\n".join(run.problems)
    assert "headroom-cut/summary.json unreadable" in probs
    assert "headroom-partial/summary.json unreadable" in probs
    assert "| 8/10 against TC1 7/10: +10.0 [+0.0, +30.0]" in text  # the good run still counts


def test_traces_without_a_row_are_named_and_left_out(run_dir, tmp_path):
    root = tmp_path / "run"
    shutil.copytree(run_dir, root, ignore=shutil.ignore_patterns("report*"))
    cell = root / "simulation" / "traces" / "single" / "platform" / "gss"
    tr = load_trace(next(cell.glob("episode_*.npz")))
    tr.meta["seed"] = 1077  # an episode that episodes.csv does not list
    save_trace(cell / "episode_001077.npz", tr)
    report = build_report(root)
    probs = "\n".join(report.problems)
    assert "simulation/traces: 1 traces have no row in episodes.csv" in probs
    assert "gss single platform seed 1077" in probs
    for fig in report.figures.values():
        assert all(e.seed != 1077 for e in fig.episodes)


def test_cli_writes_the_report(run_dir, tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["report", str(run_dir), "--out", str(out), "--episodes-per-motion", "1", "--quiet"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert str(out / "report.md") in printed
    assert (out / "report.md").exists() and len(list((out / "views").glob("*.rrd"))) == 8
    assert main(["report", str(tmp_path / "nope")]) == 2


def test_a_sparse_run_names_the_embedded_model_and_what_is_missing(tmp_path):
    root = tmp_path / "run"
    (root / "simulation").mkdir(parents=True)
    (root / "verify.json").write_text('{"model": null}')
    report = build_report(root)
    md = report.path.read_text()
    assert "**model**: the embedded model" in md and "model**: `None`" not in md
    assert "experiment/ is missing" in "\n".join(report.problems)
    assert "## Problems\n\nNone." not in md


def test_falls_chart_plots_the_fall_diagnosis_counts(tmp_path):
    from gss.report.charts import falls_chart
    from gss.report.views import write_view
    from gss.studies.fall_diagnosis import PHASES, SATURATIONS

    cells = [
        {
            "controller": "TC1",
            "motion": "single",
            "impact": "none",
            "fall_phases": {"single support": 3, "lift-off": 1},
            "saturations": {"zmp edge": 4, "torque": 1},
        },
        {"controller": "TE1", "motion": "single", "impact": "none", "fall_phases": {}},
    ]
    fig = falls_chart(cells, tmp_path)
    assert fig.data["cells"] == ["TC1 single none"]  # a cell without falls is left out
    assert fig.data["phases"][0][PHASES.index("single support")] == 3
    assert fig.data["phases"][0][PHASES.index("lift-off")] == 1
    assert sum(fig.data["phases"][0]) == 4
    assert fig.data["saturations"][0][SATURATIONS.index("zmp edge")] == 4
    assert imread(fig.png).shape[0] > 100
    assert verify(write_view(fig, tmp_path / "falls.rrd")).ok


def test_a_screened_controller_is_shown_on_its_seeds_and_is_never_the_best():
    from gss.report.tables import table8_markdown, table8_rows

    def cell(ctrl, k, n, **extra):
        rate = k / n if n else None
        ci = list(wilson(k, n)) if n else None
        return {
            "controller": ctrl,
            "motion": "single",
            "preset": "p",
            "impact": "none",
            "applies": True,
            "episodes": n,
            "successes": k,
            "success_rate": rate,
            "ci95": ci,
            **extra,
        }

    summary = {
        "cells": [
            cell("TC1", 3, 4),
            cell("TB2", 1, 1, only_falls_of="TC1"),  # 100 % of one seed: not a rate
            cell("TE1", 0, 0, only_falls_of="TC1"),
        ]
    }
    rows = table8_rows(summary)
    best = next(r for r in rows if r["kind"] == "best")
    assert best["cells"]["none"]["controller"] == "TC1"
    md = table8_markdown(rows)
    assert "1/1 of TC1's falls" in md and "not run: TC1 stood" in md
    assert "| **best (max)** | TC1 3/4" in md
