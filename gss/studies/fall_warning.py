"""How early a controller's learned value warns of its own falls (docs/design.md#fall-warning).

A switcher that leaves the best controller only where that controller's value predicts a fall
(the `home=` rule) can act no earlier than the value warns, and another controller can rescue
a fall only from states one to three seconds before it (docs/design.md#headroom). This study
fits the option values (gss.learning.options) on the training episodes of recordings of one
controller, then on the held-out episodes reports per floor (a fraction of the standing return):
the standing episodes in which the value went below it (false alarms: the seeds such a switcher
puts at risk), the falls it warned of at least `--lead` seconds ahead, and the warnings' lead
times. Values where the data gives no support (largest affiliation below the model's minimum)
count as no warning: extrapolated values there are zero, which would read as a certain fall.

With `--switches JOURNAL` (a `gss headroom --policy` run's episodes.jsonl, on the held-out
seeds) it also reads the value at each state where the improved policy left the base: a switcher
on this value can act there only if the value there is lower than in the standing episodes.

Run: python -m gss.studies.fall_warning RECORDINGS... [--controller TC1] [--split 70]
         [--groups platform,flip,...] [--features 3] [--width 1.0] [--horizon 6]
         [--plot fall_warning.png] [--switches HEADROOM_OUT/episodes.jsonl]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES
from gss.data.transitions import Transitions
from gss.learning.options import OptionValues

DEFAULT_FLOORS = (0.1, 0.2, 0.3, 0.4, 0.5)


@dataclass
class EpisodeValue:
    """One held-out episode: whether it fell, when it ended, and the value (a fraction of the
    standing return; +inf where unsupported) at the sampled times."""

    fell: bool
    end: float
    t: np.ndarray
    value: np.ndarray
    seed: int | None = None


@dataclass
class PolicySwitch:
    """Where a `gss headroom --policy` run left its base: the episode, the time (s), the
    controller it switched to, and how the base and the policy ended on that seed."""

    seed: int
    t: float
    to: str
    base_stood: bool
    policy_stood: bool


def warning_table(
    episodes: list[EpisodeValue], floors: tuple[float, ...] = DEFAULT_FLOORS, lead: float = 1.0
) -> list[dict]:
    """Per floor: false alarms (standing episodes whose value went below it) and their share of
    the sampled standing times, warned falls (below it at least `lead` s before the fall), and
    the lead times of the first warning of every fall that had one."""
    stood = [e for e in episodes if not e.fell]
    fell = [e for e in episodes if e.fell]
    rows = []
    for f in floors:
        alarms = sum(bool((e.value < f).any()) for e in stood)
        samples = sum(len(e.value) for e in stood)
        below = sum(int((e.value < f).sum()) for e in stood)
        leads = []
        for e in fell:
            hit = np.flatnonzero(e.value < f)
            if hit.size:
                leads.append(float(e.end - e.t[hit[0]]))
        rows.append(
            {
                "floor": f,
                "stood": len(stood),
                "false_alarms": alarms,
                "alarm_time_share": below / samples if samples else 0.0,
                "fell": len(fell),
                "warned": sum(x >= lead for x in leads),
                "leads": sorted(leads),
            }
        )
    return rows


def policy_switches(journal: Path) -> list[PolicySwitch]:
    """Every switch away from the base recorded in a headroom policy journal, by seed and time."""
    from gss.studies.runner import read_journal

    out = []
    for rec in read_journal(journal).values():
        r = rec.get("result") or {}
        for p in r.get("points", []):
            if p.get("chosen") and p["chosen"] != p["base"]:
                t = p["tick"] * CONTROL_DT
                ends = bool(r["base_success"]), bool(r["success"])
                out.append(PolicySwitch(int(r["seed"]), t, p["chosen"], *ends))
    return sorted(out, key=lambda s: (s.seed, s.t))


def values_at_switches(
    switches: list[PolicySwitch], episodes: list[EpisodeValue], window: float = 0.5
) -> list[dict]:
    """Per switch on a held-out seed: the value at the last sampled state at or before it, its
    minimum over the `window` s before, and how often the standing episodes are that low (the
    share of their sampled states at or below it, and how many of them dip to it): the false
    alarms a floor that flags this state would bring. Only a seed's first switch is read: the
    policy's trajectory is the base's (the recorded episode's) only up to there."""
    by_seed = {e.seed: e for e in episodes}
    firsts: dict[int, PolicySwitch] = {}
    for s in switches:
        if s.seed not in firsts or s.t < firsts[s.seed].t:
            firsts[s.seed] = s
    stood = [e for e in episodes if not e.fell]
    pooled = np.concatenate([e.value for e in stood]) if stood else np.empty(0)
    rows = []
    for s in sorted(firsts.values(), key=lambda s: s.seed):
        e = by_seed.get(s.seed)
        if e is None:
            continue
        i = int(np.searchsorted(e.t, s.t + 1e-9)) - 1
        if i < 0:
            continue
        v = float(e.value[i])
        rows.append(
            {
                "switch": s,
                "value": v,
                "window_min": float(e.value[(e.t > s.t - window) & (e.t <= s.t + 1e-9)].min()),
                "before_fall": float(e.end - s.t) if e.fell else None,
                "standing_share": float((pooled <= v).mean()) if pooled.size else 0.0,
                "standing_episodes": sum(bool((x.value <= v).any()) for x in stood),
            }
        )
    return rows


def held_out_values(
    tr: Transitions,
    options: OptionValues,
    controller: int,
    min_support: float,
    stride: int,
    seeds: list[int] | None = None,
) -> list[EpisodeValue]:
    """EpisodeValue of every episode in `tr` under `options`' value of `controller` (episode e
    gets `seeds[e]` if given)."""
    if controller not in options.controllers:
        raise ValueError(f"the training episodes hold no ticks of {CONTROLLER_NAMES[controller]}")
    stand = 1.0 / (1.0 - options.gamma)
    out = []
    for e in range(tr.n_episodes):
        rows = np.flatnonzero(tr.episode == e)
        picked = rows[::stride]
        v = np.empty(len(picked))
        for k, i in enumerate(picked):  # one state at a time, as the stabilizer evaluates it
            val, ok = options.value_of(tr.x[i], controller, min_support)
            v[k] = val / stand if ok else np.inf
        fell = bool(tr.terminal[rows].any())
        end = float(tr.tick[rows[-1]] + 1) * CONTROL_DT
        seed = seeds[e] if seeds is not None else None
        out.append(EpisodeValue(fell, end, tr.tick[picked] * CONTROL_DT, v, seed))
    return out


def plot_warnings(episodes: list[EpisodeValue], rows: list[dict], lead: float, path: Path) -> Path:
    """The value against the time left to each held-out episode's end (falls in colour,
    standing episodes grey) beside false alarms and warned falls per floor, as a PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), dpi=100, layout="constrained")
    ax, bx = fig.subplots(1, 2)
    for e in episodes:
        v = np.where(np.isfinite(e.value), e.value, np.nan)  # unsupported: a gap
        left = e.end - e.t
        if e.fell:
            ax.plot(left, v, lw=1.2)
        else:
            ax.plot(left, v, color="0.75", lw=0.6, zorder=0)
    ax.set_xlim(5.0, 0.0)
    ax.set_xlabel("time to the episode's end (s); coloured: falls")
    ax.set_ylabel("value / standing return")
    floors = [r["floor"] for r in rows]
    bx.plot(
        floors, [r["false_alarms"] / max(r["stood"], 1) for r in rows], "o-", label="false alarms"
    )
    bx.plot(
        floors,
        [r["warned"] / max(r["fell"], 1) for r in rows],
        "s-",
        label=f"falls warned ≥ {lead:g} s ahead",
    )
    bx.set_xlabel("floor")
    bx.set_ylabel("share of standing / falling episodes")
    bx.set_ylim(-0.02, 1.02)
    bx.legend()
    fig.savefig(path)
    return path


def _seed(path: Path) -> int:
    from gss.data.sources import recording_seed

    seed = recording_seed(path)
    if seed is None:
        raise ValueError(f"{path}: not an episode_<seed> recording")
    return seed


def main(argv: list[str] | None = None) -> int:
    from gss.data.recordings import recording_files
    from gss.data.sources import load_transitions
    from gss.estimation.system_variables import VARIABLE_NAMES
    from gss.learning.train import TrainConfig, option_values_for, weighted_reward

    d = TrainConfig()
    ap = argparse.ArgumentParser(prog="python -m gss.studies.fall_warning")
    ap.add_argument("inputs", nargs="+", type=Path, help="recordings or folders of them")
    ap.add_argument("--controller", default="TC1", choices=CONTROLLER_NAMES)
    ap.add_argument("--split", type=int, default=70, help="seeds below it train, the rest test")
    ap.add_argument(
        "--groups",
        default="platform,dplatform,flip,dflip,zmp,torso,dtorso,com,dcom",
        help="variable groups the value chooses from",
    )
    ap.add_argument("--features", type=int, default=d.option_features)
    ap.add_argument("--width", type=float, default=1.0, help="fraction of a variable's spread")
    ap.add_argument("--horizon", type=float, default=d.option_horizon, help="seconds")
    ap.add_argument("--lead", type=float, default=1.0, help="seconds a warning must come ahead")
    ap.add_argument("--stride", type=int, default=4, help="ticks between evaluated states")
    ap.add_argument("--plot", type=Path, help="write the value traces and the table as a PNG")
    ap.add_argument(
        "--switches",
        type=Path,
        help="a `gss headroom --policy` journal (episodes.jsonl or its folder): the value where "
        "that policy left the base",
    )
    args = ap.parse_args(argv)
    journal = args.switches
    if journal is not None and journal.is_dir():
        journal = journal / "episodes.jsonl"
    if journal is not None and not journal.is_file():
        ap.error(f"--switches {args.switches}: no headroom journal there")
    files = recording_files(args.inputs)
    train_files = [f for f in files if _seed(f) < args.split]
    test_files = [f for f in files if _seed(f) >= args.split]
    if not train_files or not test_files:
        ap.error(f"--split {args.split} leaves no training or no held-out recordings")
    cfg = TrainConfig(
        option_groups=tuple(args.groups.split(",")),
        option_features=args.features,
        option_width=args.width,
        option_horizon=args.horizon,
    )
    cfg.validate()
    tr = load_transitions(train_files)
    options, chosen = option_values_for(
        tr,
        weighted_reward(tr.reward, tr.terminal, cfg.tracking_weight),
        cfg,
        np.random.default_rng(cfg.seed),
    )
    if options is None:
        ap.error("no controller had enough ticks in the training recordings")
    c = CONTROLLER_NAMES.index(args.controller)
    names = [VARIABLE_NAMES[i] for i in chosen.get(args.controller, [])]
    print(f"{args.controller}'s value over {', '.join(names)} ({len(tr)} training transitions)")
    episodes = held_out_values(
        load_transitions(test_files),
        options,
        c,
        cfg.min_support,
        args.stride,
        seeds=[_seed(f) for f in test_files],
    )
    head = f"{'floor':>5}  {'false alarms':>14}  {'time below':>10}  warned ≥ {args.lead:g} s"
    print(f"{head}  leads (s)")
    rows = warning_table(episodes, lead=args.lead)
    for row in rows:
        leads = np.round(row["leads"], 1)
        q = f"median {np.median(leads):.2f}, max {leads.max():.1f}" if len(leads) else "none"
        print(
            f"{row['floor']:5.2f}  {row['false_alarms']:5d} of {row['stood']:<5d}  "
            f"{row['alarm_time_share']:10.2%}  {row['warned']:5d} of {row['fell']:<5d}  {q}"
        )
    if journal is not None:
        stood = sum(not e.fell for e in episodes)
        _print_switches(values_at_switches(policy_switches(journal), episodes), stood)
    if args.plot is not None:
        print(f"wrote {plot_warnings(episodes, rows, args.lead, args.plot)}")
    return 0


def _print_switches(rows: list[dict], stood: int) -> None:
    print(f"the value where the policy left the base ({len(rows)} switches on held-out seeds):")
    for r in rows:
        s = r["switch"]
        fate = "stands" if r["before_fall"] is None else f"falls {r['before_fall']:.2f} s later"
        print(
            f"  seed {s.seed} {s.t:6.2f} s -> {s.to:<4} (base {fate}; policy "
            f"{'stood' if s.policy_stood else 'fell'}): value {r['value']:.3f}, "
            f"min over 0.5 s before {r['window_min']:.3f}; standing states at or below it "
            f"{r['standing_share']:.1%}, in {r['standing_episodes']} of {stood} standing episodes"
        )


if __name__ == "__main__":
    sys.exit(main())
