"""`gss dataset`: recordings (.rrd files or folders of them) to a parquet transition dataset."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dataset",
        help="build a LeRobot v3 parquet dataset of transitions from recordings",
        description="Read every episode recording (.rrd) named or found under the folders, pair "
        "its ticks into transitions <x, I, ddtheta, r, x'> (never across episodes) and write "
        "them as a LeRobot v3 dataset (observation.state, action = ddtheta, next.reward, "
        "next.done, ...): meta/info.json, meta/tasks.parquet, meta/episodes, meta/stats.json, "
        "meta/gss/episodes.parquet and data/chunk-*/file-*.parquet.",
    )
    p.add_argument("sources", nargs="+", type=Path, metavar="RRD_OR_DIR")
    p.add_argument("--out", type=Path, required=True, help="dataset folder")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the dataset at --out (never a folder that is not a dataset)",
    )
    p.add_argument(
        "--repair",
        action="store_true",
        help="repair recordings whose writer was killed (keeps <name>.rrd.orig)",
    )
    p.add_argument(
        "--skip-bad",
        action="store_true",
        help="skip unreadable recordings (listed in info.json) instead of stopping",
    )
    p.add_argument("--rows-per-file", type=int, default=None, help="transitions per data file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from gss.data.dataset import ROWS_PER_FILE, build_dataset

    result = build_dataset(
        args.sources,
        args.out,
        overwrite=args.overwrite,
        repair=args.repair,
        skip_bad=args.skip_bad,
        rows_per_file=args.rows_per_file or ROWS_PER_FILE,
        progress=not args.no_progress,
    )
    for msg in result.skipped:
        print(f"gss dataset: skipped {msg}", file=sys.stderr)
    print(f"dataset   {result.out}")
    print(f"episodes  {result.episodes} ({len(result.skipped)} skipped)")
    print(
        f"rows      {result.transitions} transitions in {result.seconds:.2f} s "
        f"({result.rate:,.0f} transitions/s)"
    )
    return 0
