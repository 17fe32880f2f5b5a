"""`gss evaluate`: success rates of controllers × motions × presets (× impact), Table 8 style."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gss.catalog import CONTROLLER_NAMES, MOTIONS
from gss.commands.options import add_command_delay, output_folder
from gss.studies.evaluate import (
    all_cells,
    evaluate,
    expand,
    fall_table,
    impact_cells,
    paired_table,
    table8,
)
from platform_sim.presets import PRESETS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="seeded success-rate study of the balance controllers")
    p.add_argument(
        "--controller",
        default="all",
        help="TC1..FB3, track1..3, fixed, gss or gss:MODEL.npz; list or all",
    )
    p.add_argument("--motion", default="double", help="double, single, stepping; list or all")
    p.add_argument("--preset", default="sim-tilt", help="platform presets; list or all")
    p.add_argument(
        "--impact", action="store_true", help="also run every cell with platform impacts"
    )
    p.add_argument(
        "--impact-only",
        action="store_true",
        help="run only the cells with impacts (where the controllers differ most)",
    )
    p.add_argument("--impact-kind", choices=["platform", "push"], default="platform")
    p.add_argument("--episodes", type=int, default=10, help="episodes per cell")
    p.add_argument("--seed", type=int, default=1000, help="first seed; cells share the seeds")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per episode")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (default: $RAY_ADDRESS; unset: the local pool)",
    )
    p.add_argument(
        "--screen",
        metavar="CONTROLLER",
        default=None,
        help="run the other Table 5 controllers on the seeds this one fell on, and on every "
        "seed only those that could beat the best, each stopped once it could at most tie: "
        "the same oracle and best (max) for a fraction of the episodes (the rest's own rates "
        "are not measured)",
    )
    p.add_argument("--no-noise", action="store_true", help="switch sensor noise off")
    add_command_delay(p)
    p.add_argument(
        "--out",
        type=Path,
        default=Path("recordings/evaluate"),
        help="results folder; the same command run again resumes from its journal (episodes.jsonl)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    if args.duration <= 0:
        raise ValueError("--duration must be positive")
    controllers = expand(args.controller, CONTROLLER_NAMES, "controller")
    motions = expand(args.motion, MOTIONS, "motion")
    presets = expand(args.preset, PRESETS, "preset")
    impacts = impact_cells(args.impact, args.impact_only, args.impact_kind)
    cells = all_cells(controllers, motions, presets, impacts)
    output_folder(args.out)
    summary = evaluate(
        cells,
        args.episodes,
        args.seed,
        args.duration,
        args.out,
        args.workers,
        not args.no_noise,
        args.address,
        command_delay=args.command_delay,
        screen=args.screen,
    )
    written = json.loads((args.out / "summary.json").read_text())
    print(table8(summary, written["oracle"]))
    paired = paired_table(written["paired"])
    if paired:
        print(paired)
    falls = fall_table(summary)
    if falls:
        print(falls)
    print(f"\nwrote {args.out / 'summary.json'} and {args.out / 'episodes.csv'}")
    return 0
