"""`gss headroom`: what a state-feedback switcher can gain over the best controller."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES, IMPACTS, MOTIONS, applies
from gss.commands.options import output_folder
from gss.episode.spec import EpisodeSpec
from gss.studies.evaluate import expand, wilson
from gss.studies.headroom import (
    MIN_GAIN,
    RULES,
    BranchPoint,
    HeadroomJob,
    price,
    rescuers_text,
    run_headroom,
    summarize,
)
from gss.studies.paired import compare_success
from gss.studies.runner import Task, other_settings_note, run_tasks


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "headroom",
        help="branch the best controller's states under independent platform futures: "
        "what switching controllers from the state can gain",
    )
    p.add_argument("--controller", default="TC1", help="the base (best) controller")
    p.add_argument("--motion", default="double", choices=MOTIONS)
    p.add_argument("--preset", default="sim-tilt")
    p.add_argument("--impact", default="none", choices=IMPACTS)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=1000, help="first seed")
    p.add_argument("--duration", type=float, default=20.0, help="s of platform motion")
    p.add_argument("--futures", type=int, default=8, help="platform futures per branch point")
    p.add_argument("--every", type=float, default=1.0, help="s between branch points")
    p.add_argument("--start", type=float, default=0.5, help="s of the first branch point")
    p.add_argument("--window", type=float, default=0.5, help="s an alternative holds")
    p.add_argument(
        "--horizon", type=float, default=None, help="s of each rollout (default: until γⁿ ≤ 0.01)"
    )
    p.add_argument(
        "--candidates",
        default="all",
        help="alternatives to roll out (a list, or all that apply to the motion)",
    )
    p.add_argument(
        "--before-fall",
        type=float,
        default=None,
        metavar="S",
        help="branch only in the last S s before the base falls (seeds it stands on give none)",
    )
    p.add_argument(
        "--policy",
        action="store_true",
        help="run the improved policy (switches by the rollouts' estimates; decides every "
        "--every s, holds its pick --window s) and compare it with the base on the same seeds",
    )
    p.add_argument(
        "--rule",
        choices=RULES,
        default="gain",
        help="what --policy switches on: gain (the return gain's interval above --min-gain) or "
        "rescue (only an alternative standing in significantly more futures than the base)",
    )
    p.add_argument(
        "--min-gain",
        type=float,
        default=MIN_GAIN,
        help=f"return an alternative must gain at the 95%% interval's low end (default {MIN_GAIN})",
    )
    p.add_argument(
        "--all-points",
        action="store_true",
        help="roll the alternatives out at every branch point, also where the base stands in "
        "every future (by default they are skipped there: no fall to avoid)",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("recordings/headroom"),
        help="results folder; the same command run again resumes from its journal (episodes.jsonl)",
    )
    p.set_defaults(func=_run)


def _run_job(job: HeadroomJob) -> dict:
    r = run_headroom(job)
    return {
        "seed": r.seed,
        "success": r.success,
        "base_success": r.base_success,
        "ticks": r.ticks,
        "switches": r.switches,
        "points": [p.row() for p in r.points],
    }


def _jobs(args: argparse.Namespace) -> list[HeadroomJob]:
    if args.episodes < 1 or args.futures < 2:
        raise ValueError("--episodes must be at least 1 and --futures at least 2")
    for name in ("duration", "every", "start", "window"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name} must be positive")
    if args.horizon is not None and args.horizon < args.window:
        raise ValueError("--horizon must be at least --window")
    if args.policy and args.every < args.window:
        raise ValueError("--policy decides every --every s: it must be at least --window")
    if args.rule != "gain" and not args.policy:
        raise ValueError("--rule is what --policy switches on: give --policy too")
    if args.policy and args.before_fall is not None:
        raise ValueError("--before-fall picks states of the base's own episode, not --policy's")
    names = [c for c in CONTROLLER_NAMES if applies(c, args.motion)]
    candidates = tuple(
        names if args.candidates == "all" else expand(args.candidates, names, "controller")
    )
    for name in (args.controller, *candidates):
        if name not in CONTROLLER_NAMES or not applies(name, args.motion):
            raise ValueError(f"{name} is not a Table 5 controller of the {args.motion} motion")
    jobs = []
    for i in range(args.episodes):
        spec = EpisodeSpec(
            args.preset,
            args.seed + i,
            args.duration,
            args.impact,
            controller=args.controller,
            motion=args.motion,
        )
        spec.validate()
        jobs.append(
            HeadroomJob(
                spec,
                candidates,
                args.futures,
                args.every,
                args.start,
                args.window,
                args.horizon,
                args.policy,
                args.before_fall,
                args.min_gain,
                not args.all_points,
                args.rule,
            )
        )
    return jobs


def _run(args: argparse.Namespace) -> int:
    jobs = _jobs(args)
    out: Path = args.out
    output_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    j = jobs[0]
    setting = "|".join(
        str(v)
        for v in (
            j.spec.controller,
            j.spec.preset,
            j.spec.motion,
            j.spec.impact,
            j.spec.duration,
            j.candidates,
            j.futures,
            j.every,
            j.start,
            j.window,
            j.horizon,
            j.policy,
            j.before_fall,
            j.min_gain,
            j.screen,
            j.rule,
        )
    )
    tasks = [Task(f"{setting}|{job.spec.seed}", job) for job in jobs]
    episodes, failed = [], []
    for rec in run_tasks(tasks, _run_job, args.workers, out / "episodes.jsonl", "headroom"):
        if rec["ok"]:
            episodes.append(rec["result"])
        else:
            failed.append(f"seed {rec['key'].rsplit('|', 1)[1]}: {rec['error']}")
    episodes.sort(key=lambda e: e["seed"])
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    settings.pop("func", None)
    report = write_report(out, episodes, settings)
    print(report)
    note = other_settings_note(out / "episodes.jsonl", tasks)
    if note:
        print(note)
    for line in failed:
        print(f"failed: {line}")
    return 1 if failed else 0


def points_from_rows(rows: list[dict], min_gain: float) -> list[BranchPoint]:
    """Branch points back from their CSV/JSON rows."""
    out = []
    for r in rows:
        returns = np.array([[float(v) for v in row.split()] for row in r["returns"].split(";")])
        fell = np.array([[c == "1" for c in row] for row in r["fell"].split(";")])
        out.append(
            BranchPoint(
                int(r["seed"]),
                int(r["tick"]),
                r["names"].split(),
                returns,
                fell,
                r.get("chosen") or None,
                min_gain,
                r.get("support") or "",
                _float(r.get("support_s")),
            )
        )
    return out


def _float(v: object) -> float:
    """A number from a JSON or CSV cell; NaN where it is missing or empty."""
    return float("nan") if v is None or v == "" else float(v)


def write_report(out: Path, episodes: list[dict], settings: dict) -> str:
    """headroom.csv, episodes.csv, summary.json and headroom.png; returns the printed text."""
    rows = [row for e in episodes for row in e["points"]]
    points = points_from_rows(rows, float(settings.get("min_gain", MIN_GAIN)))
    if rows:
        with (out / "headroom.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    with (out / "episodes.csv").open("w", newline="") as fh:
        fields = ["seed", "success", "base_success", "ticks", "switches"]
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(episodes)
    summary = {
        "settings": settings,
        **summarize(points, by_phase=settings.get("motion") == "stepping"),
    }
    n = len(episodes)
    base = np.array([e["base_success"] for e in episodes], dtype=bool)
    summary["episodes"] = n
    summary["base_success"] = int(base.sum())
    if not settings.get("policy"):  # the points are the base's own states
        falls = {e["seed"] for e in episodes if not e["base_success"]}
        rescued = falls & {r["seed"] for r in summary.get("rescue_states", [])}
        summary["falls_with_rescue"] = {"falls": len(falls), "seeds": sorted(rescued)}
    lines = [
        f"base {settings.get('controller')}: {base.sum()}/{n} stood "
        f"[{_pct(wilson(int(base.sum()), n))}]",
    ]
    if settings.get("policy"):
        pol = np.array([e["success"] for e in episodes], dtype=bool)
        cmp = compare_success(pol, base)
        summary["policy_success"] = int(pol.sum())
        summary["policy_vs_base"] = cmp.__dict__
        summary["policy_switches"] = int(sum(e["switches"] for e in episodes))
        lines.append(
            f"improved policy (rule {settings.get('rule', 'gain')}): {pol.sum()}/{n} stood "
            f"[{_pct(wilson(int(pol.sum()), n))}]; "
            f"against the base {cmp.text()}; {summary['policy_switches']} switches"
        )
        lines += _switch_lines(points, episodes)
    s = summary
    if points:
        lines += [
            f"branch points: {s['branch_points']}; the base falls in some future at "
            f"{100 * s['risky_share']:.0f} % of them (alternatives rolled out at "
            f"{s['branch_points'] - s['base_only']})",
            f"some alternative better by more than {settings.get('min_gain', MIN_GAIN)} "
            f"(95 % interval): {100 * s['better_share']:.1f} % of the states "
            f"({100 * s['better_share_corrected']:.1f} % Bonferroni-corrected)",
            f"  gain there: median {s['median_gain']:.2f}, mean {s['mean_gain']:.2f} "
            f"(return units; standing the whole horizon ≈ 100)",
            f"  stand rate there: base {_frac(s['base_stands_where_better'])}, the better "
            f"alternative {_frac(s['better_stands'])}; it stands in more futures than the base "
            f"at {_frac(s['better_stands_more_share'])} of them (the rest only fall later)",
            f"  by controller: {s['better_by_controller']}",
            f"some alternative stands in significantly more futures than the base (one-sided "
            f"exact test): {100 * s['rescue_share']:.1f} % of the states",
            *_rescue_lines(s["rescue_states"], s.get("falls_with_rescue")),
            *_detour_lines(s["detours"]),
            *_phase_lines(s["detours_by_phase"]),
        ]
        plot(points, s["detours"], out / "headroom.png", s["detours_by_phase"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    lines.append(f"\nwrote {out / 'headroom.csv'}, {out / 'episodes.csv'}, {out / 'summary.json'}")
    return "\n".join(lines)


def _switch_lines(points: list[BranchPoint], episodes: list[dict]) -> list[str]:
    """Each switch of the improved policy: what its rollouts promised, and how the seed ended
    for the policy and for the base alone."""
    ends = {e["seed"]: (e["success"], e["base_success"]) for e in episodes}
    word = {True: "stood", False: "fell"}
    lines = []
    for p in points:
        if not p.chosen or p.chosen == p.names[0]:
            continue
        stood = (~p.fell).sum(axis=1)
        ok, base_ok = ends[p.seed]
        lines.append(
            f"  seed {p.seed} at {p.tick * CONTROL_DT:.1f} s to {p.chosen}: "
            f"{stood[p.names.index(p.chosen)]} of {p.fell.shape[1]} futures stood, the base "
            f"{stood[0]}; the policy {word[ok]}, the base alone {word[base_ok]}"
        )
    return ["switches:", *lines] if lines else []


def _rescue_lines(states: list[dict], falls: dict | None) -> list[str]:
    """Where the rescues are: each state with a rescuer, and (for the base's own episodes) how
    many of its falls have one among their branch points."""
    lines = []
    if falls is not None:
        lines.append(
            f"falls of the base with a rescue state: {len(falls['seeds'])} of {falls['falls']}"
        )
    for r in states:
        lines.append(
            f"  seed {r['seed']} at {r['tick'] * CONTROL_DT:.1f} s: {rescuers_text(r)} "
            f"futures stood, the base {r['base_stood']}"
        )
    return lines


def _detour_lines(detours: dict[str, dict[str, int]]) -> list[str]:
    """One line per alternative: what a detour to it gains and costs where it was rolled out."""
    if not detours:
        return []
    lines = ["a detour to each alternative, at the points where it was rolled out:"]
    for name, d in detours.items():
        safe = d["safe_points"]
        at_safe = (
            f"; where the base stood in every future ({safe} points) it fell in some at "
            f"{100 * d['falls_where_safe'] / safe:.0f} % of them, in "
            f"{price(d):.1f} % of their futures"
            if safe
            else ""
        )
        lines.append(
            f"  {name}: {d['points']} points; significantly more futures stood than the base at "
            f"{d['rescues']}, fewer at {d['harms']}{at_safe}"
        )
    return lines


def _phase_lines(by_phase: dict[str, dict[str, dict[str, int]]]) -> list[str]:
    """Per gait phase: how many safe states, each alternative's price there, and the rescues."""
    priced = _priced(by_phase)
    if not priced:
        return []
    lines = [
        "by gait phase (time into the support at the branch point): the share of the futures "
        "a detour fell in where the base stood in every one; rescues"
    ]
    for label, per in priced.items():
        safe = max(d["safe_points"] for d in per.values())
        prices = ", ".join(f"{n} {price(d):.0f} %" for n, d in per.items() if d["safe_futures"])
        rescued = ", ".join(f"{n} {d['rescues']}" for n, d in per.items() if d["rescues"])
        lines.append(f"  {label}: {safe} safe points; {prices}; rescues: {rescued or 'none'}")
    return lines


def _priced(
    by_phase: dict[str, dict[str, dict[str, int]]],
) -> dict[str, dict[str, dict[str, int]]]:
    """The phases where some detour ran from a state the base was safe at (a price to show)."""
    return {k: v for k, v in by_phase.items() if any(d["safe_points"] for d in v.values())}


def _pct(ci: tuple[float, float]) -> str:
    return f"{100 * ci[0]:.0f}–{100 * ci[1]:.0f} %"


def _frac(v: float) -> str:
    return "–" if not np.isfinite(v) else f"{100 * v:.0f} %"


def plot(
    points: list[BranchPoint],
    by_alternative: dict[str, dict[str, int]],
    path: Path,
    by_phase: dict[str, dict[str, dict[str, int]]] | None = None,
) -> None:
    """Per branch point with alternatives: the best one's gain with its interval (coloured where
    it counts), and the base's stand rate against the best alternative's; with the summary's
    per-alternative counts (`detours`) from safe points, a third panel of each one's price
    there beside its rescues, and with them per gait phase (`detours_by_phase`) a fourth: the
    price by phase and alternative, with the rescues written in."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tried = [p for p in points if len(p.names) > 1]
    paid = {k: d for k, d in by_alternative.items() if d["safe_points"]}
    phases = _priced(by_phase or {})
    panels = 2 + bool(paid) + bool(paid and phases)
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 4.5))
    ax, bx = axes[:2]
    tried.sort(key=lambda p: p.gains()[:, 0].max())
    for rank, p in enumerate(tried):
        g = p.gains()
        j = int(np.argmax(g[:, 0]))
        colour = "tab:red" if p.best_better() is not None else "0.5"
        lo, hi = np.clip(g[j, 1:], -250, 250)
        ax.plot([rank, rank], [lo, hi], color=colour, lw=1)
        ax.plot(rank, g[j, 0], "o", ms=3, color=colour)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("branch points with alternatives, by the best one's gain")
    ax.set_ylabel("return gain over the base (95 % interval)")
    ax.set_title(
        "red: better by more than the minimum gain\n"
        f"({len(points) - len(tried)} points where the base always stood not shown)",
        fontsize=9,
    )
    base = np.array([1 - p.fell[0].mean() for p in tried])
    best = np.array([(1 - p.fell[1:].mean(axis=1)).max() for p in tried])
    jitter = np.random.default_rng(0).uniform(-0.02, 0.02, (2, len(tried)))
    bx.scatter(base + jitter[0], best + jitter[1], s=10, alpha=0.6)
    bx.plot([0, 1], [0, 1], "k", lw=0.5)
    bx.set_xlabel("base stands (share of futures)")
    bx.set_ylabel("best alternative stands")
    if paid:  # --all-points: what a detour costs where the base was safe, beside what it rescues
        cx, at = axes[2], np.arange(len(paid))
        cost = [price(d) for d in paid.values()]
        gain = [100 * d["rescues"] / d["points"] for d in paid.values()]
        cx.bar(at - 0.2, cost, 0.4, color="tab:red", label="falls in futures the base stands in")
        cx.bar(at + 0.2, gain, 0.4, color="tab:green", label="states it rescues")
        cx.set_xticks(at, list(paid))
        cx.set_ylabel("%")
        cx.set_title("a detour's price where the base was safe, and its rescues", fontsize=9)
        cx.legend(fontsize=8)
    if paid and phases:  # the same price per gait phase: where a switch is cheap
        _phase_panel(axes[3], phases, list(paid))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _phase_panel(ax, phases: dict[str, dict[str, dict[str, int]]], names: list[str]) -> None:
    """A grid of each alternative's price where the base was safe, per gait phase (rows)."""
    grid = np.full((len(phases), len(names)), np.nan)
    for i, per in enumerate(phases.values()):
        for j, name in enumerate(names):
            d = per.get(name)
            if d:
                grid[i, j] = price(d)
            if d and d["rescues"]:
                ax.text(j, i, f"+{d['rescues']}", ha="center", va="center", fontsize=8)
    im = ax.imshow(grid, cmap="Reds", vmin=0, aspect="auto")
    ax.set_xticks(np.arange(len(names)), names)
    ax.set_yticks(np.arange(len(phases)), list(phases), fontsize=7)
    ax.set_title("price (% of futures fallen) by gait phase; +n: rescues there", fontsize=9)
    ax.figure.colorbar(im, ax=ax, fraction=0.05)
