"""`gss urdf`: write the one generated GoRoBoT-II URDF."""

from __future__ import annotations

import argparse
from pathlib import Path

from gss.commands.options import output_file
from robot_io.robot_model import generate_urdf, load_params


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("urdf", help="write the robot's URDF (generated from the parameter file)")
    p.add_argument("--out", type=Path, required=True, help="URDF file to write")
    p.add_argument(
        "--params", type=Path, default=None, help="robot parameter TOML (default: packaged)"
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    output_file(args.out)
    text = generate_urdf(load_params(args.params))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0
