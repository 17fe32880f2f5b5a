"""`gss verify`: Table 8 (simulation) and Section 6.2 (Table 9 presets, 3 s windows) in one run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gss.catalog import CONTROLLER_NAMES, MOTIONS
from gss.commands.options import output_folder
from gss.studies.evaluate import expand, paired_table, table8
from gss.studies.verify import (
    VerifyConfig,
    episode_count,
    experiment_counts,
    experiment_table,
    run_verify,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "verify", help="the paper's verification protocol: learned stabilizer vs every controller"
    )
    p.add_argument("--model", default=None, help="model .npz (default: the embedded model)")
    p.add_argument("--motion", default="all", help="double, single, stepping; list or all")
    p.add_argument("--controller", default="all", help="the Table 5 controllers to compare")
    p.add_argument(
        "--baseline",
        default="fixed",
        help="reference floors run beside them (fixed, track1..3; list, or none)",
    )
    p.add_argument("--preset", default="sim-tilt", help="the simulation preset (Section 5.1)")
    p.add_argument("--episodes", type=int, default=20, help="simulation episodes per cell")
    p.add_argument("--seed", type=int, default=1000, help="first simulation seed")
    p.add_argument("--duration", type=float, default=20.0, help="s per simulation episode")
    p.add_argument("--impact-kind", choices=["platform", "push"], default="platform")
    p.add_argument(
        "--experiment-episodes",
        type=int,
        default=20,
        help="Section 6.2 episodes per motion and controller (0: skip that part)",
    )
    p.add_argument("--experiment-seed", type=int, default=1000)
    p.add_argument("--experiment-duration", type=float, default=12.0, help="s per episode")
    p.add_argument("--window", type=float, default=3.0, help="stability window (s)")
    p.add_argument(
        "--record",
        type=int,
        default=1,
        help="full recordings of the first N learned-stabilizer seeds",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--address", default=None, help="Ray cluster address (default: $RAY_ADDRESS; unset: local)"
    )
    p.add_argument("--out", type=Path, default=Path("recordings/verify"))
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    cfg = VerifyConfig(
        model=args.model,
        motions=expand(args.motion, MOTIONS, "motion"),
        controllers=expand(args.controller, CONTROLLER_NAMES, "controller"),
        baselines=[]
        if args.baseline.strip() == "none"
        else expand(args.baseline, [], "controller"),
        preset=args.preset,
        episodes=args.episodes,
        seed=args.seed,
        duration=args.duration,
        impact_kind=args.impact_kind,
        experiment_episodes=args.experiment_episodes,
        experiment_seed=args.experiment_seed,
        experiment_duration=args.experiment_duration,
        window=args.window,
        record=args.record,
    )
    cfg.validate()
    output_folder(args.out)
    print(f"gss verify: {episode_count(cfg)} episodes into {args.out}")
    info = run_verify(cfg, args.out, args.workers, args.address)
    print(info["seeds"])
    sim = json.loads((args.out / "simulation" / "summary.json").read_text())
    print("\nSimulation (Table 8)")
    print(table8(sim["cells"], sim["oracle"]))
    paired = paired_table(sim.get("paired", []))
    if paired:
        print(paired)
    rows = experiment_counts(args.out)
    if rows:
        print(f"\nExperiment protocol (Section 6.2, {cfg.window:g} s windows)")
        print(experiment_table(rows))
    print(f"\nwrote {args.out}; `gss report {args.out}` draws the figures")
    return 0
