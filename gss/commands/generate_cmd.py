"""`gss generate`: training recordings from the model-based controllers (resumable)."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from gss.catalog import CONTROLLER_NAMES, MOTIONS
from gss.commands.options import output_folder
from gss.studies.evaluate import expand, impact_cells
from gss.studies.generate import generate, plan
from platform_sim.presets import get_preset


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help="training data: seeded episodes of the 18 controllers")
    p.add_argument("--motion", default="all", help="double, single, stepping; list or all")
    p.add_argument("--controller", default="all", help="which Table 5 controllers; list or all")
    p.add_argument("--preset", default="sim-tilt", help="platform preset")
    p.add_argument("--impact", action="store_true", help="also every cell with impacts")
    p.add_argument("--impact-only", action="store_true", help="only the cells with impacts")
    p.add_argument("--impact-kind", choices=["platform", "push"], default="platform")
    p.add_argument("--episodes", type=int, default=4, help="episodes per controller and cell")
    p.add_argument(
        "--switching",
        type=int,
        default=12,
        help="episodes per cell that switch controllers and levels at random",
    )
    p.add_argument(
        "--dither",
        type=float,
        default=0.0,
        help="noise on the switching episodes' action targets, so the joint mapping is "
        "identifiable (0.1 measured well; 0: none)",
    )
    p.add_argument(
        "--switch-pool",
        default=None,
        help="families or controllers the switching episodes switch among, e.g. TC,TE,TB "
        "(default: every one that applies to the motion)",
    )
    p.add_argument("--seed", type=int, default=0, help="first training seed (evaluate from 1000)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per episode")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (default: $RAY_ADDRESS; unset: the local pool)",
    )
    p.add_argument("--out", type=Path, default=Path("recordings/train"))
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.duration <= 0:
        raise ValueError("--duration must be positive")
    get_preset(args.preset)
    output_folder(args.out)
    motions = expand(args.motion, MOTIONS, "motion")
    controllers = expand(args.controller, CONTROLLER_NAMES, "controller")
    impacts = impact_cells(args.impact, args.impact_only, args.impact_kind)
    jobs = plan(
        args.out,
        motions,
        impacts,
        args.preset,
        args.episodes,
        args.switching,
        args.seed,
        args.duration,
        controllers,
        args.dither,
        args.switch_pool.replace(",", "+") if args.switch_pool else None,
    )
    outcome: Counter[str] = Counter()
    for s in generate(jobs, args.workers, args.address):
        if "error" in s:
            outcome["error"] += 1
            print(f"episode failed twice: {s['error']} ({s['spec']})", file=sys.stderr)
        else:
            outcome["stood" if s["success"] else "fell"] += 1
    done = len(jobs) - sum(outcome.values())
    print(
        f"{len(jobs)} episodes under {args.out}: {outcome['stood']} new stood, "
        f"{outcome['fell']} new fell, {outcome['error']} raised, {done} already there"
    )
    return 1 if outcome["error"] else 0
