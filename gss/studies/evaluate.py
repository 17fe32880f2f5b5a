"""Success rates of controllers × motions × presets × impacts, the way Table 8 reports them.

Every cell runs the same seeds (seed, seed + 1, …), so cells are paired comparisons. Each
episode runs in a process of its own on all local cores; a cell a controller does not apply to
(a foot family without a swing foot) is marked, not failed.
"""

from __future__ import annotations

import csv
import json
import os
import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from functools import cache
from itertools import product
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES, LEARNED, MOTIONS, applies, parse_controller
from gss.episode.factory import check_controller_ready
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.studies.fall_diagnosis import PHASES, SATURATIONS, diagnose
from gss.studies.fall_diagnosis import count as count_falls
from gss.studies.paired import compare_success
from gss.studies.runner import Task, run_tasks
from gss.studies.traces import episode_trace, save_trace, windows
from gss.timeline import COMMAND_DELAY
from platform_sim.presets import PRESETS, get_preset
from robot_io.robot_model import RobotParams, load_params

# A --screen contender runs on the rest of the seeds in chunks of this many per worker, and stops
# once its successes plus the seeds left could at most tie the cell's best.
CONTENDER_CHUNK = 4


@dataclass(frozen=True)
class Cell:
    controller: str
    motion: str
    preset: str
    impact: str | None

    @property
    def applies(self) -> bool:
        return applies(self.controller, self.motion)


def impact_cells(impact: bool, only: bool, kind: str) -> list[str | None]:
    """The impact settings to run (`--impact`, `--impact-only`): none, none and `kind`, or
    `kind` alone."""
    if only:
        return [kind]
    return [None, kind] if impact else [None]


def expand(value: str, allowed: Iterable[str], what: str) -> list[str]:
    """'all' or a comma-separated list, checked against the allowed names."""
    allowed = list(allowed)
    if value.strip() == "all":
        return allowed
    names = [v.strip() for v in value.split(",") if v.strip()]
    if not names:
        raise ValueError(f"no {what} given")
    for name in names:
        if what == "controller":
            check_controller_ready(name)  # a missing model fails here, not in every episode
        elif what == "preset":
            get_preset(name)
        elif name not in allowed:
            raise ValueError(f"unknown {what} {name!r}; use one of {', '.join(allowed)} or all")
    return names


def wilson(successes: int, episodes: int) -> tuple[float, float]:
    if episodes == 0:
        return float("nan"), float("nan")
    ci = binomtest(successes, episodes).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class EpisodeJob:
    """One episode and what its worker keeps of it besides the result row."""

    spec: EpisodeSpec
    trace: str | None = None  # write its compact trace here (gss.studies.traces)
    recording: str | None = None  # write its full .rrd into this directory
    window: float | None = None  # add its stability windows (s) to the row


def cell_dir(spec: EpisodeSpec) -> Path:
    """`<motion>/<impact>/<controller>`: where a cell's traces and recordings go."""
    name = re.sub(r"[^\w.=-]+", "_", spec.controller).strip("_") or "controller"
    return Path(spec.motion) / (spec.impact or "none") / name


def _run_one(job: EpisodeJob | EpisodeSpec) -> dict:
    if isinstance(job, EpisodeSpec):
        job = EpisodeJob(job)
    spec = job.spec
    res = run_episode(spec, estimate=parse_controller(spec.controller)[0] == LEARNED)
    p = _robot_params()
    dt = res.signals["t"][1] - res.signals["t"][0] if res.ticks else CONTROL_DT
    diagnosis = diagnose(
        res.signals,
        res.diagnostics,
        (p.lower, p.upper, p.max_velocity, p.max_torque),
        not res.success,
        float(dt),
    )
    row = {
        "controller": spec.controller,
        "motion": spec.motion,
        "preset": spec.preset,
        "impact": spec.impact or "none",
        "seed": spec.seed,
        "success": res.success,
        "failure_time": "" if res.success else round(float(res.failure_time), 3),
        "failure_reason": res.failure_reason,
        **diagnosis,
        "torque_p99": round(torque_p99(res.diagnostics["joint_torque"]), 2),
        "liftoff_wait_s": res.liftoff_wait_s,
        "touchdown_delay_s": "" if res.touchdown_delay_s is None else res.touchdown_delay_s,
        "wall_s": round(res.wall_time, 3),
    }
    if job.trace or job.window:
        trace = episode_trace(res)
        if job.trace:
            save_trace(job.trace, trace)
        if job.window:
            row["windows"] = windows(trace, job.window)
    if job.recording:
        res.save(Path(job.recording), overwrite=True)  # a journaled rerun of this same episode
    return row


def torque_p99(joint_torque: np.ndarray) -> float:
    """The largest over the joints of each joint's 99th percentile of |τ| in an episode (N·m):
    what the drive must deliver repeatedly, against its rating (docs/workspace.md)."""
    if len(joint_torque) == 0:
        return 0.0
    return float(np.percentile(np.abs(joint_torque), 99, axis=0).max())


@cache
def _robot_params() -> RobotParams:
    return load_params()


def evaluate(
    cells: list[Cell],
    episodes: int,
    seed: int,
    duration: float,
    out: Path,
    workers: int | None = None,
    sensor_noise: bool = True,
    address: str | None = None,
    traces: bool = False,
    record_first: int = 0,
    window: float | None = None,
    label: str = "evaluate",
    command_delay: int = COMMAND_DELAY,
    screen: str | None = None,
) -> list[dict]:
    """Run every applicable cell; write summary.json and episodes.csv to `out`.

    With `screen` (a Table 5 controller among `cells`), the other Table 5 controllers run first
    only on the seeds it fell on (a seed it stood on is an oracle success whatever the others
    do), then on every seed those that could still beat the cell's best (`next_contender`): the
    oracle and the best are exact for a fraction of the episodes, and the cells of the rest are
    marked `only_falls_of` (docs/design.md#evaluation).

    Finished episodes are journaled in `out/episodes.jsonl`: running the same command again
    after an interruption only runs the rest. With `traces`, every episode's trace goes to
    `out/traces/<cell>/episode_<seed>.npz`; the first `record_first` seeds of each learned-
    stabilizer cell are also recorded in full under `out/recordings/<cell>/`; with `window`,
    each episode's stability windows go to `out/windows.csv`.
    """
    if screen is not None and screen not in CONTROLLER_NAMES:
        raise ValueError(f"--screen {screen}: only a Table 5 controller can screen the others")
    if screen is not None and screen not in {c.controller for c in cells}:
        raise ValueError(f"--screen {screen}: it must be one of the controllers evaluated")
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(seed, seed + episodes))

    def job(sp: EpisodeSpec) -> EpisodeJob:
        name = f"episode_{sp.seed:06d}"
        record = sp.controller.startswith("gss") and sp.seed - seed < record_first
        return EpisodeJob(
            sp,
            trace=str(out / "traces" / cell_dir(sp) / f"{name}.npz") if traces else None,
            recording=str(out / "recordings" / cell_dir(sp)) if record else None,
            window=window,
        )

    def run(todo: list[tuple[Cell, list[int]]], desc: str) -> list[dict]:
        specs = [
            EpisodeSpec(
                c.preset,
                s,
                duration,
                c.impact,
                sensor_noise,
                True,
                c.controller,
                c.motion,
                command_delay=command_delay,
            )
            for c, cell_seeds in todo
            if c.applies
            for s in cell_seeds
        ]
        by_key = {json.dumps(asdict(sp), sort_keys=True): sp for sp in specs}
        tasks = [Task(k, job(sp)) for k, sp in by_key.items()]
        journal = out / "episodes.jsonl"
        return [
            rec["result"] if rec["ok"] else _error_row(by_key[rec["key"]], rec["error"])
            for rec in run_tasks(tasks, _run_one, workers, journal, desc, address=address)
        ]

    screened = [c for c in cells if screen is not None and _screened(c.controller, screen)]
    rows = run([(c, seeds) for c in cells if c not in screened], label)
    if screened:
        rows += run(
            [(c, _falls(rows, screen, c)) for c in screened], f"{label}: on {screen}'s falls"
        )
        completed: list[Cell] = []
        stopped: dict[Cell, int] = {}  # a contender stopped once it could at most tie: its bound
        chunk = CONTENDER_CHUNK * (workers or os.cpu_count() or 1)
        while (c := next_contender(rows, screen, screened, completed, stopped)) is not None:
            rest = sorted(set(seeds) - set(_falls(rows, screen, c)))
            best = cell_best(rows, screen, completed, c)
            desc = f"{label}: {c.controller}, which could beat the best"
            for i in range(0, len(rest), chunk):
                part = rest[i : i + chunk]
                rows += run([(c, part)], f"{desc} ({i + len(part)}/{len(rest)})")
                left = len(rest) - i - len(part)
                reach = _successes(rows, c.controller, c) + left
                if left and reach <= best:
                    # it can no longer beat the best: the rest of the seeds would not tell
                    stopped[c] = reach
                    break
            else:
                completed.append(c)
        screened = [c for c in screened if c not in completed]
    rows.sort(key=lambda r: (r["controller"], r["motion"], r["preset"], r["impact"], r["seed"]))
    if window:
        _write_windows(out / "windows.csv", rows)
    rows = [{k: v for k, v in r.items() if k != "windows"} for r in rows]
    with (out / "episodes.csv").open("w", newline="") as fh:
        # every column any row has, in first-seen order (a journal may predate a column)
        fields = list(dict.fromkeys(k for r in rows for k in r)) if rows else ["seed"]
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    summary = []
    for c in cells:
        entry = {**asdict(c), "impact": c.impact or "none", "applies": c.applies}
        if c.applies:
            mine = [
                r
                for r in rows
                if (r["controller"], r["motion"], r["preset"], r["impact"])
                == (c.controller, c.motion, c.preset, c.impact or "none")
            ]
            k = sum(r["success"] for r in mine)
            lo, hi = wilson(k, len(mine))
            if c in screened:
                entry["only_falls_of"] = screen
                if c in stopped:  # run on more than the falls, then stopped (see above)
                    entry["at_most"] = stopped[c]
            entry.update(
                episodes=len(mine),
                successes=k,
                success_rate=k / len(mine) if mine else None,
                ci95=[lo, hi] if mine else None,
                torque_p99=max(
                    (r["torque_p99"] for r in mine if r["torque_p99"] != ""), default=None
                ),
                touchdown_delay_s=_median(r.get("touchdown_delay_s", "") for r in mine),
                **count_falls(mine),
            )
        else:
            entry.update(
                episodes=0,
                successes=0,
                success_rate=None,
                ci95=None,
                note="does not apply: the foot families need a swing foot",
            )
        summary.append(entry)
    # a --screen run's controllers with nothing to run (the screen never fell) are still in the
    # oracle: it is the screen's, every seed stood
    unrun = [
        (c.controller, c.motion, c.preset, c.impact or "none")
        for c in screened
        if c.applies and not _cell_rows(rows, c.controller, c)
    ]
    oracle = oracle_cells(rows, unrun)
    (out / "summary.json").write_text(
        json.dumps(
            {
                "episodes_per_cell": episodes,
                "seed": seed,
                "duration": duration,
                "cells": summary,
                "oracle": oracle,
                "paired": paired_cells(rows, order=[c.controller for c in cells], unrun=unrun),
            },
            indent=2,
        )
    )
    return summary


def _cell_rows(rows: list[dict], controller: str, c: Cell) -> list[dict]:
    key = (controller, c.motion, c.preset, c.impact or "none")
    return [r for r in rows if (r["controller"], r["motion"], r["preset"], r["impact"]) == key]


def _falls(rows: list[dict], screen: str, c: Cell) -> list[int]:
    """The seeds the screening controller fell on in cell `c`'s motion, preset and impact."""
    return sorted(r["seed"] for r in _cell_rows(rows, screen, c) if not r["success"])


def _successes(rows: list[dict], controller: str, c: Cell) -> int:
    return sum(bool(r["success"]) for r in _cell_rows(rows, controller, c))


def cell_best(rows: list[dict], screen: str, completed: list[Cell], c: Cell) -> int:
    """Successes of the best so far in `c`'s motion, preset and impact: the screen's, or a
    controller's completed on every seed."""
    key = (c.motion, c.preset, c.impact)
    done = [d.controller for d in completed if (d.motion, d.preset, d.impact) == key]
    return max(_successes(rows, x, c) for x in [screen, *done])


def next_contender(
    rows: list[dict],
    screen: str,
    screened: list[Cell],
    completed: list[Cell],
    stopped: Iterable[Cell] = (),
) -> Cell | None:
    """The screened cell to run on every seed next, or None when the best is known.

    A controller stands on at most the seeds the screen stood on plus those of the screen's
    falls it stood on. The one with the highest such bound above its cell's best so far (the
    screen and the controllers completed) runs next, until no bound is above the best: then
    each cell's best is exact. One that could at most tie the best is not run (the best found
    first stays the best), and one stopped part way (`stopped`) is not taken again.
    """
    stopped = set(stopped)
    open_ = [c for c in screened if c not in completed and c not in stopped]
    bound = {c: _successes(rows, screen, c) + _successes(rows, c.controller, c) for c in open_}
    above = [c for c in open_ if bound[c] > cell_best(rows, screen, completed, c)]
    return max(above, key=bound.__getitem__) if above else None


def _screened(controller: str, screen: str) -> bool:
    """Whether `--screen` runs this controller only on the screening controller's falls."""
    return controller in CONTROLLER_NAMES and controller != screen


def _error_row(sp: EpisodeSpec, error: str) -> dict:
    """An episode that raised twice: a failure with its error, never dropped."""
    return {
        "controller": sp.controller,
        "motion": sp.motion,
        "preset": sp.preset,
        "impact": sp.impact or "none",
        "seed": sp.seed,
        "success": False,
        "failure_time": "",
        "failure_reason": f"error: {error}",
        "fall_phase": "",
        "saturated": "",
        "torque_p99": "",
        "liftoff_wait_s": "",
        "touchdown_delay_s": "",
        "wall_s": 0.0,
    }


def _median(values: Iterable[str | float | None]) -> float | None:
    """The median of the values that are numbers (a journal row may lack the column)."""
    got = [float(v) for v in values if v not in ("", None)]
    return round(float(np.median(got)), 4) if got else None


WINDOW_COLUMNS = ("controller", "motion", "preset", "impact", "seed")


def _write_windows(path: Path, rows: list[dict]) -> None:
    """One row per stability window of every episode (an episode that raised has none)."""
    fields = [*WINDOW_COLUMNS, "window", "t0", "t1", "stable"]
    fields += ["theta_p1", "theta_p2", "dtheta_p1", "dtheta_p2"]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for r in rows:
            for w in r.get("windows", []):
                writer.writerow({**{k: r[k] for k in WINDOW_COLUMNS}, **w})


def oracle_outcomes(by_ctrl: dict[str, dict[int, bool]]) -> dict[int, bool] | None:
    """Per seed, whether some Table 5 controller stood (`by_ctrl`: controller → seed → stood).

    None unless at least two controllers ran and every seed's answer is known: some controller
    stood on it, or every one of them ran it and fell. A `--screen` run leaves the others unrun
    only on seeds the screening controller stood on, so its oracle is exact.
    """
    if len(by_ctrl) < 2:
        return None
    out = {}
    for s in sorted(set().union(*by_ctrl.values())):
        ran = [v[s] for v in by_ctrl.values() if s in v]
        if not any(ran) and len(ran) < len(by_ctrl):
            return None
        out[s] = any(ran)
    return out


def _groups(
    rows: list[dict], unrun: Iterable[tuple[str, str, str, str]] = ()
) -> dict[tuple, dict[str, dict[int, bool]]]:
    """(motion, preset, impact) → controller → seed → stood; `unrun` (controller, motion,
    preset, impact) are controllers a run meant to run there that had no seed to run."""
    groups: dict[tuple, dict[str, dict[int, bool]]] = {}
    for r in rows:
        key = (r["motion"], r["preset"], r["impact"])
        groups.setdefault(key, {}).setdefault(r["controller"], {})[r["seed"]] = bool(r["success"])
    for controller, *key in unrun:
        if tuple(key) in groups:
            groups[tuple(key)].setdefault(controller, {})
    return groups


def oracle_cells(rows: list[dict], unrun: Iterable[tuple[str, str, str, str]] = ()) -> list[dict]:
    """Per motion, preset and impact: seeds that *some* Table 5 controller survived.

    The ceiling a switcher among those controllers could reach (docs/design.md#evaluation); only
    where at least two of them ran or were meant to (`unrun`, see `_groups`) and every seed's
    answer is known (`oracle_outcomes`).
    """
    out = []
    for (motion, preset, impact), everyone in _groups(rows, unrun).items():
        by_ctrl = {c: v for c, v in everyone.items() if c in CONTROLLER_NAMES}
        seeds = oracle_outcomes(by_ctrl)
        if seeds is None:
            continue
        k = sum(seeds.values())
        lo, hi = wilson(k, len(seeds))
        out.append(
            {
                "motion": motion,
                "preset": preset,
                "impact": impact,
                "episodes": len(seeds),
                "successes": k,
                "success_rate": k / len(seeds),
                "ci95": [lo, hi],
                "controllers": len(by_ctrl),
            }
        )
    return out


def paired_cells(
    rows: list[dict],
    order: list[str] | None = None,
    unrun: Iterable[tuple[str, str, str, str]] = (),
) -> list[dict]:
    """Per motion, preset and impact: every controller that is not one of Table 5 (the learned
    stabilizer above all), and the oracle, against the best Table 5 controller on the seeds both
    ran (docs/design.md#evaluation): seeds won and lost, the difference of success rates with
    its paired-bootstrap 95 % interval, and the exact McNemar p. Of controllers tied for the
    best, the first in `order` (the run's controller list; default: as the rows list them) is
    the one compared against, as Table 8's "best (max)" is, and the others are named
    (`tied`); `unrun` as in `oracle_cells`."""
    out = []
    for (motion, preset, impact), by_ctrl in _groups(rows, unrun).items():
        table5 = {c: v for c, v in by_ctrl.items() if c in CONTROLLER_NAMES}
        if not table5:
            continue
        # the best is of the controllers that ran every seed (not those a --screen run ran
        # only on its screening controller's falls)
        most = max(len(v) for v in table5.values())
        rate = {c: sum(v.values()) / len(v) for c, v in table5.items() if len(v) == most}
        rank = {c: i for i, c in enumerate(dict.fromkeys([*(order or []), *table5]))}
        first = sorted(rate, key=rank.__getitem__)
        best = max(first, key=rate.__getitem__)  # max keeps the first of a tie
        tied = [c for c in first if c != best and rate[c] == rate[best]]
        others = {c: v for c, v in by_ctrl.items() if c not in CONTROLLER_NAMES}
        oracle = oracle_outcomes(table5)
        if oracle is not None:
            others["oracle"] = oracle
        for name, outcome in others.items():
            seeds = sorted(set(outcome) & set(table5[best]))
            if not seeds:
                continue
            a = np.array([outcome[s] for s in seeds])
            b = np.array([table5[best][s] for s in seeds])
            cmp = compare_success(a, b)
            out.append(
                {
                    "motion": motion,
                    "preset": preset,
                    "impact": impact,
                    "controller": name,
                    "against": best,
                    "tied": tied,
                    "episodes": cmp.n,
                    "won": cmp.a_wins,
                    "lost": cmp.b_wins,
                    "difference": cmp.difference,
                    "ci95": [cmp.low, cmp.high],
                    "p_value": cmp.p_value,
                }
            )
    return out


def paired_table(paired: list[dict]) -> str:
    """One line per paired comparison (empty when there is none)."""
    if not paired:
        return ""
    lines = ["\npaired on the same seeds, against the best Table 5 controller of the cell:"]
    for p in paired:
        lo, hi = p["ci95"]
        lines.append(
            f"  {p['motion']} {p['preset']} {p['impact']}: {p['controller']} − {p['against']} "
            f"{100 * p['difference']:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] "
            f"({p['won']} won, {p['lost']} lost of {p['episodes']}; McNemar p = "
            f"{p['p_value']:.3g})"
            + (f"; {p['against']} ties with {', '.join(p['tied'])}" if p.get("tied") else "")
        )
    return "\n".join(lines)


def table8(summary: list[dict], oracle: list[dict] | None = None) -> str:
    """The paper's Table 8 layout: per motion, success without and with impact, per controller.

    "best (max)" is over the Table 5 controllers only (the paper's "model-based (max)");
    "oracle" counts seeds that any of them survived.
    """
    lines = []
    for preset in dict.fromkeys(e["preset"] for e in summary):
        lines.append(f"\npreset {preset}")
        lines.append(f"{'motion':10s}{'controller':12s}{'without impact':>26s}{'with impact':>26s}")
        for motion in [m for m in MOTIONS if any(e["motion"] == m for e in summary)]:
            best = {}
            for ctrl in dict.fromkeys(e["controller"] for e in summary):
                cells = {
                    e["impact"]: e
                    for e in summary
                    if (e["preset"], e["motion"], e["controller"]) == (preset, motion, ctrl)
                }
                if not cells:
                    continue
                txt = []
                for imp in ("none", "platform", "push"):
                    if imp == "none" or imp in cells:
                        e = cells.get(imp)
                        txt.append(_fmt(e))
                        full = e and not e.get("only_falls_of")  # see evaluate(screen=)
                        if full and e.get("success_rate") is not None and ctrl in CONTROLLER_NAMES:
                            if e["success_rate"] > best.get(imp, (-1.0, ""))[0]:
                                best[imp] = (e["success_rate"], ctrl)
                with_imp = txt[1] if len(txt) > 1 else "-"
                lines.append(f"{motion:10s}{ctrl:12s}{txt[0]:>26s}{with_imp:>26s}")
            b = [
                _best(best.get(i))
                for i in ("none", next((i for i in best if i != "none"), "platform"))
            ]
            lines.append(f"{motion:10s}{'best (max)':12s}{b[0]:>26s}{b[1]:>26s}")
            orc = {
                o["impact"]: o
                for o in oracle or []
                if (o["preset"], o["motion"]) == (preset, motion)
            }
            if orc:
                o = [
                    _fmt({**orc[i], "applies": True}) if i in orc else "-"
                    for i in ("none", next((i for i in orc if i != "none"), "platform"))
                ]
                lines.append(f"{motion:10s}{'oracle':12s}{o[0]:>26s}{o[1]:>26s}")
    return "\n".join(lines)


def fall_table(summary: list[dict]) -> str:
    """Per cell: how many falls came in each contact phase, and what saturated before them."""
    cells = [e for e in summary if e.get("fall_phases") or e.get("saturations")]
    if not cells:
        return ""
    short = {"single support": "single", "double support": "double", "weight shift": "shift"}
    heads = [short.get(p, p) for p in PHASES] + [s.replace("joint ", "") for s in SATURATIONS]
    lines = [
        "\nfalls by phase | what saturated in the 0.5 s before the support began to tip",
        f"{'cell':34s}" + "".join(f"{h:>13s}" for h in heads),
    ]
    for e in cells:
        name = f"{e['controller']} {e['motion']} {e['preset']} {e['impact']}"
        ph, sa = e.get("fall_phases", {}), e.get("saturations", {})
        vals = [ph.get(p, 0) for p in PHASES] + [sa.get(s, 0) for s in SATURATIONS]
        lines.append(f"{name[:33]:34s}" + "".join(f"{v:>13d}" for v in vals))
    return "\n".join(lines)


def _best(entry: tuple[float, str] | None) -> str:
    """The best controller of a column; no name when every controller failed every episode."""
    if entry is None:
        return "-"
    rate, name = entry
    return f"{name} {100 * rate:.0f}%" if rate > 0 else "none (0%)"


def screened_text(e: dict) -> str | None:
    """How a `--screen` run's cell that counts only the screen's falls reads in a table (None
    for any other cell): its count there, or that the screen never fell."""
    screen = e.get("only_falls_of")
    if not screen:
        return None
    if not e["episodes"]:
        return f"not run: {screen} stood"
    if e.get("at_most") is not None:
        return f"at most {e['at_most']} (stopped after {e['episodes']} seeds)"
    return f"{e['successes']}/{e['episodes']} of {screen}'s falls"


def _fmt(e: dict | None) -> str:
    if e is None:
        return "-"
    if not e["applies"]:
        return "n/a"
    screened = screened_text(e)
    if screened is not None:
        return screened
    if not e["episodes"]:
        return "-"
    lo, hi = e["ci95"]
    rate = 100 * e["success_rate"]
    return f"{e['successes']}/{e['episodes']} {rate:.0f}% [{100 * lo:.0f}–{100 * hi:.0f}]"


def all_cells(
    controllers: list[str], motions: list[str], presets: list[str], impacts: list[str | None]
) -> list[Cell]:
    return [Cell(c, m, p, i) for c, m, p, i in product(controllers, motions, presets, impacts)]


__all__ = [
    "CONTROLLER_NAMES",
    "PRESETS",
    "Cell",
    "all_cells",
    "evaluate",
    "expand",
    "fall_table",
    "paired_table",
    "table8",
]
