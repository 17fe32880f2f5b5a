"""Success tables in the paper's layouts: Table 8 (simulation) and Table 9 (experiment).

The rows are built as data first and rendered to Markdown second, so the report, the bar chart
and the tests all read the same numbers straight out of summary.json and windows.csv.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES, MOTIONS
from gss.report.rundir import is_gss
from gss.studies.evaluate import screened_text, wilson
from gss.studies.headroom import rescuers_text


def _motions(names) -> list[str]:
    names = list(dict.fromkeys(names))
    return [m for m in MOTIONS if m in names] + [m for m in names if m not in MOTIONS]


def impacts_of(cells: list[dict]) -> list[str]:
    """'none' first, then every impact kind present."""
    found = dict.fromkeys(str(c["impact"]) for c in cells)
    return ["none"] + [i for i in found if i != "none"]


def table8_rows(summary: dict) -> list[dict[str, Any]]:
    """Per preset and motion: one row per controller, then 'best (max)' and 'oracle'.

    Each row maps impact → the summary cell (or None); best is over the Table 5 controllers
    only, as in evaluate.table8; oracle rows come from summary['oracle'].
    """
    cells, oracle = summary["cells"], summary.get("oracle") or []
    impacts = impacts_of(cells)
    rows = []
    for preset in dict.fromkeys(c["preset"] for c in cells):
        mine = [c for c in cells if c["preset"] == preset]
        for motion in _motions(c["motion"] for c in mine):
            here = [c for c in mine if c["motion"] == motion]
            best: dict[str, dict | None] = dict.fromkeys(impacts)
            for ctrl in dict.fromkeys(c["controller"] for c in here):
                by_imp = {c["impact"]: c for c in here if c["controller"] == ctrl}
                rows.append(_row("controller", preset, motion, ctrl, by_imp, impacts))
                for imp, c in by_imp.items():
                    full = not c.get("only_falls_of")  # a --screen run's others: not a rate
                    if ctrl in CONTROLLER_NAMES and c.get("applies") and c["episodes"] and full:
                        b = best.get(imp)
                        if b is None or c["success_rate"] > b["success_rate"]:
                            best[imp] = c
            rows.append(_row("best", preset, motion, "best (max)", best, impacts))
            orc = {
                o["impact"]: {**o, "applies": True}
                for o in oracle
                if (o.get("preset"), o.get("motion")) == (preset, motion)
            }
            if orc:
                rows.append(_row("oracle", preset, motion, "oracle", orc, impacts))
    return rows


def _row(kind, preset, motion, ctrl, by_imp, impacts) -> dict[str, Any]:
    return {
        "kind": kind,
        "preset": preset,
        "motion": motion,
        "controller": ctrl,
        "cells": {i: by_imp.get(i) for i in impacts},
    }


def fmt_cell(c: dict | None, kind: str = "controller") -> str:
    if c is None:
        return "–"
    if not c.get("applies", True):
        return "n/a"
    screened = screened_text(c)
    if screened is not None:
        return screened
    if not c["episodes"]:
        return "no episodes"
    lo, hi = c.get("ci95") or wilson(c["successes"], c["episodes"])
    txt = (
        f"{c['successes']}/{c['episodes']} {100 * c['success_rate']:.1f}% "
        f"[{100 * lo:.0f}–{100 * hi:.0f}]"
    )
    if kind == "best":
        return f"{c['controller']} {txt}" if c["successes"] else "none (0%)"
    return txt


def _esc(s: str) -> str:
    return str(s).replace("|", "\\|")


def table8_markdown(rows: list[dict]) -> str:
    """One Markdown table per preset; 95% Wilson intervals in brackets."""
    out = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        mine = [r for r in rows if r["preset"] == preset]
        impacts = list(mine[0]["cells"])
        heads = ["without impact"] + [f"with {i} impact" for i in impacts[1:]]
        out += [f"**preset `{preset}`**", ""]
        out.append("| motion | controller | " + " | ".join(heads) + " |")
        out.append("|---|---|" + "---|" * len(heads))
        for r in mine:
            name = {"best": "**best (max)**", "oracle": "*oracle*"}.get(
                r["kind"], f"`{_esc(r['controller'])}`"
            )
            vals = [_esc(fmt_cell(r["cells"][i], r["kind"])) for i in impacts]
            out.append(f"| {r['motion']} | {name} | " + " | ".join(vals) + " |")
        out.append("")
    return "\n".join(out)


def paired_markdown(paired: list[dict]) -> str:
    """The learned stabilizer (and the oracle) against the cell's best Table 5 controller on the
    same seeds; empty without comparisons (an older run, or no Table 5 controller in it)."""
    if not paired:
        return ""
    lines = [
        "| motion | preset | impact | controller | against | difference [95 %] | won / lost "
        "| McNemar p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in paired:
        lo, hi = r["ci95"]
        lines.append(
            f"| {r['motion']} | {r['preset']} | {r['impact']} | {_esc(r['controller'])} | "
            f"{_against(r)} | {_points(r['difference'], lo, hi)} "
            f"| {r['won']} / {r['lost']} of {r['episodes']} | {r['p_value']:.3g} |"
        )
    return "\n".join(lines) + "\n"


def _points(difference: float, lo: float, hi: float) -> str:
    """A difference of rates and its interval, in points: '+6.0 [+2.0, +11.0]'."""
    return f"{100 * difference:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"


def _against(r: dict) -> str:
    """The controller compared against, with those tied with it for the best (if any)."""
    tied = r.get("tied") or []  # summaries written before ties were named have none
    return r["against"] + (f" (tied: {', '.join(tied)})" if tied else "")


def headroom_markdown(summary: dict) -> str:
    """The key figures of a `gss headroom` run (its summary.json)."""
    st = summary.get("settings", {})
    lines = [
        f"`gss headroom` on {st.get('controller', '?')}, motion {st.get('motion', '?')}, "
        f"{st.get('preset', '?')}, impact {st.get('impact', '?')}: "
        f"{summary.get('branch_points', 0)} branch points on {summary.get('episodes', 0)} "
        f"seeds, {st.get('futures', '?')} futures each.",
        "",
        f"- some alternative better by more than {st.get('min_gain', '?')} return units "
        f"(95 %): {100 * summary.get('better_share', 0):.1f} % of the states "
        f"({100 * summary.get('better_share_corrected', 0):.1f} % Bonferroni-corrected), "
        f"mean gain {summary.get('mean_gain', 0):.2f}",
        f"- the base falls in some future at {100 * summary.get('risky_share', 0):.0f} % of them",
    ]
    if "rescue_share" in summary:
        lines.append(
            "- some alternative stands in significantly more of the futures than the base at "
            f"{100 * summary['rescue_share']:.1f} % of the states{_rescue_text(summary)}"
        )
    if "falls_with_rescue" in summary:
        f = summary["falls_with_rescue"]
        lines.append(f"- falls of the base with such a state: {len(f['seeds'])} of {f['falls']}")
    if "policy_success" in summary:
        cmp = summary["policy_vs_base"]
        rule = f" (rule {st['rule']})" if st.get("rule") else ""
        paired = (  # older summaries carry the interval only
            f" ({cmp['a_wins']} won, {cmp['b_wins']} lost, McNemar p = {cmp['p_value']:.3g}; "
            f"{summary.get('policy_switches', '?')} switches)"
            if "p_value" in cmp
            else ""
        )
        lines.append(
            f"- improved policy{rule} {summary['policy_success']}/{summary['episodes']} against "
            f"the base's {summary['base_success']}/{summary['episodes']}: "
            f"{100 * cmp['difference']:+.1f} points [{100 * cmp['low']:+.1f}, "
            f"{100 * cmp['high']:+.1f}]{paired}"
        )
    return "\n".join(lines) + "\n"


def _rescue_text(summary: dict, shown: int = 8) -> str:
    """Where the rescues are, the first `shown` of them (older summaries do not list them)."""
    states = summary.get("rescue_states")
    if not states:
        return ""
    each = [
        f"{r['seed']} at {r['tick'] * CONTROL_DT:.1f} s ({rescuers_text(r)}, "
        f"the base {r['base_stood']})"
        for r in states[:shown]
    ]
    more = f" and {len(states) - shown} more" if len(states) > shown else ""
    return ": " + "; ".join(each) + more


def _policy_runs(headrooms: list[dict]) -> dict[tuple, dict]:
    """The `gss headroom --policy` runs by (motion, preset, impact); of several on one cell,
    the one with the most seeds."""
    out: dict[tuple, dict] = {}
    for h in headrooms:
        st = h.get("settings", {})
        if "policy_success" not in h:
            continue
        key = (st.get("motion"), st.get("preset"), st.get("impact"))
        if key not in out or h["episodes"] > out[key]["episodes"]:
            out[key] = h
    return out


def comparison_rows(summary: dict, headrooms: list[dict]) -> list[dict]:
    """Per cell where the learned stabilizer ran: it, the cell's best Table 5 controller and the
    oracle (each k/n with its 95 % Wilson interval), the learned stabilizer against the best on
    the same seeds, and the ceiling of a state-feedback switcher there: a `gss headroom
    --policy` run on the cell (its improved policy against its base on its own seeds,
    docs/design.md#headroom), or None where none was run."""
    cells = {(c["controller"], c["motion"], c["preset"], c["impact"]): c for c in summary["cells"]}
    oracle = {(o["motion"], o["preset"], o["impact"]): o for o in summary.get("oracle") or []}
    policy = _policy_runs(headrooms)
    rows = []
    for p in summary.get("paired") or []:
        if not is_gss(str(p["controller"])):
            continue
        key = (p["motion"], p["preset"], p["impact"])
        h = policy.get(key)
        ceiling = None
        if h is not None:
            st, cmp = h["settings"], h["policy_vs_base"]
            first = int(st.get("seed", 0))
            ceiling = {
                "base": st.get("controller"),
                "seeds": [first, first + int(h["episodes"]) - 1],
                "policy": [h["policy_success"], h["episodes"]],
                "base_success": [h["base_success"], h["episodes"]],
                "difference": cmp["difference"],
                "ci95": [cmp["low"], cmp["high"]],
                "won": cmp.get("a_wins"),
                "lost": cmp.get("b_wins"),
                "p_value": cmp.get("p_value"),
            }
        rows.append(
            {
                "motion": p["motion"],
                "preset": p["preset"],
                "impact": p["impact"],
                "controller": p["controller"],
                "learned": cells.get((p["controller"], *key)),
                "best": cells.get((p["against"], *key)),
                "tied": p.get("tied") or [],
                "oracle": oracle.get(key),
                "paired": p,
                "ceiling": ceiling,
            }
        )
    return rows


def _ceiling_text(c: dict | None) -> str:
    if c is None:
        return "not run"
    lo, hi = c["ci95"]
    wl = f", {c['won']} won / {c['lost']} lost" if c.get("won") is not None else ""
    return (
        f"{c['policy'][0]}/{c['policy'][1]} against {c['base']} {c['base_success'][0]}/"
        f"{c['base_success'][1]}: {_points(c['difference'], lo, hi)}{wl} "
        f"(seeds {c['seeds'][0]}–{c['seeds'][1]})"
    )


def comparison_markdown(rows: list[dict]) -> str:
    """The Table 8 comparison in one table per cell: learned stabilizer, best, oracle, the
    paired difference and the state-feedback ceiling; empty without a learned stabilizer."""
    if not rows:
        return ""
    lines = [
        "| motion | preset | impact | learned | best | oracle | learned − best [95 %] "
        "| improved policy − its base [95 %] (`gss headroom --policy`) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p = r["paired"]
        lo, hi = p["ci95"]
        best = fmt_cell(r["best"], "best") if r["best"] else p["against"]
        if r["tied"]:
            best += f" (tied: {', '.join(r['tied'])})"
        lines.append(
            f"| {r['motion']} | {r['preset']} | {r['impact']} | "
            f"`{_esc(r['controller'])}` {_esc(fmt_cell(r['learned']))} | {_esc(best)} | "
            f"{_esc(fmt_cell(r['oracle']))} | {_points(p['difference'], lo, hi)} "
            f"({p['won']} / {p['lost']}, p = {p['p_value']:.3g}) | "
            f"{_esc(_ceiling_text(r['ceiling']))} |"
        )
    return "\n".join(lines) + "\n"


def table9(summary: dict | None, windows: list[dict] | None) -> dict[str, Any]:
    """Success/overall per controller × motion (× impact): episodes and stability windows."""
    episodes: dict[tuple, tuple[int, int]] = {}
    presets: dict[str, str] = {}
    for c in (summary or {}).get("cells", []):
        if c.get("applies"):
            episodes[(c["controller"], c["motion"], c["impact"])] = (c["successes"], c["episodes"])
            presets.setdefault(c["motion"], c["preset"])
    counts: dict[tuple, list[int]] = defaultdict(lambda: [0, 0])
    for w in windows or []:
        k = counts[(w["controller"], w["motion"], w["impact"])]
        k[0] += int(w["stable"])
        k[1] += 1
        presets.setdefault(w["motion"], w["preset"])
    return {
        "episodes": episodes,
        "windows": {k: (v[0], v[1]) for k, v in counts.items()},
        "presets": presets,
    }


def table9_markdown(t9: dict[str, Any], window_s: float) -> str:
    motions = _motions(m for _, m, _ in [*t9["episodes"], *t9["windows"]])
    out = []
    for what, key in (("episodes", "episodes"), (f"{window_s:g} s windows", "windows")):
        data = t9[key]
        if not data:
            out += [f"*No {what} counts.*", ""]
            continue
        out.append(f"**{what}: success/overall**")
        out.append("")
        heads = [f"{m} (`{t9['presets'].get(m, '?')}`)" for m in motions]
        out.append("| controller | impact | " + " | ".join(heads) + " |")
        out.append("|---|---|" + "---|" * len(heads))
        for ctrl, imp in dict.fromkeys((c, i) for c, _, i in data):
            vals = []
            for m in motions:
                k_n = data.get((ctrl, m, imp))
                vals.append(
                    f"{k_n[0]}/{k_n[1]} ({100 * k_n[0] / k_n[1]:.0f}%)" if k_n and k_n[1] else "–"
                )
            out.append(f"| `{_esc(ctrl)}` | {imp} | " + " | ".join(vals) + " |")
        out.append("")
    return "\n".join(out)
