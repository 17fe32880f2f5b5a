"""`gss check-mapping MODEL`: learned joint-mapping rows vs pinocchio's, on held-out episodes."""

from __future__ import annotations

import argparse
from pathlib import Path

from gss.catalog import MOTIONS
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel
from gss.studies.evaluate import expand
from gss.studies.mapping_check import check_mapping


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-mapping", help="cosine of learned vs analytic mapping rows")
    p.add_argument(
        "model", type=Path, nargs="?", default=None, help="model file (default: the embedded one)"
    )
    p.add_argument("--motion", default="double", help="double, single, stepping; list or all")
    p.add_argument("--preset", default="sim-tilt")
    p.add_argument("--episodes", type=int, default=3, help="held-out episodes per motion")
    p.add_argument("--seed", type=int, default=5000, help="first held-out seed")
    p.add_argument("--duration", type=float, default=5.0)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    motions = expand(args.motion, MOTIONS, "motion")
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    model = GssModel.load(args.model)
    for motion in motions:
        specs = [
            EpisodeSpec(
                args.preset, args.seed + i, args.duration, None, True, True, "switch", motion
            )
            for i in range(args.episodes)
        ]
        report = check_mapping(model, specs)
        print(f"# {motion}")
        print(report.text())
        print(f"{report.raw.shape[0]} ticks of {args.episodes} held-out episodes\n")
    return 0
