"""`gss report`: the Markdown report (figures, rerun views) of a `gss verify` run directory."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="write the report (Markdown, PNG figures, rerun views) of a verification run",
        description="Read RUN_DIR (written by `gss verify`) and write report.md with Table 8/9 "
        "style tables, the paper's figures as PNGs and a rerun view (.rrd) per figure.",
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p.add_argument("--out", type=Path, default=None, help="output directory (RUN_DIR/report)")
    p.add_argument(
        "--episodes-per-motion",
        type=int,
        default=3,
        help="episodes per motion in the ZMP figures",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from gss.report import build_report

    show = not args.quiet and sys.stderr.isatty()

    def progress(items, total, desc):
        return tqdm(items, total=total, desc=desc, unit="trace", leave=False, disable=not show)

    def on_section(heading: str) -> None:
        if not args.quiet:
            print(f"  {heading}", file=sys.stderr)

    report = build_report(args.run_dir, args.out, args.episodes_per_motion, progress, on_section)
    print(f"report    {report.path}")
    print(f"figures   {report.path.parent / 'figures'} ({len(report.figures)})")
    print(f"views     {report.path.parent / 'views'} (open one with `gss view FILE.rrd`)")
    if report.problems:
        print(f"problems  {len(report.problems)} (listed in the report):", file=sys.stderr)
        for p in report.problems:
            print(f"  - {p}", file=sys.stderr)
    return 0
