"""`gss view`: open recordings in the rerun viewer with their layout (blueprint)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="open recordings (.rrd) in the rerun viewer with the default layout",
        description="Start the rerun viewer on the recordings. Each .rrd carries its layout; "
        "a file without one gets the default blueprint (.rbl) next to it on the command line.",
    )
    p.add_argument("recordings", nargs="+", type=Path, metavar="RRD")
    p.add_argument("--port", type=int, default=None, help="the viewer's own gRPC port")
    p.add_argument("--dry-run", action="store_true", help="print the command, do not run it")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from gss.recording import viewer

    for path in args.recordings:
        if not path.is_file():
            raise FileNotFoundError(f"no recording {path}")
    argv = viewer.view_command(args.recordings, port=args.port)
    if args.dry_run:
        print(" ".join(argv))
        return 0
    problem = viewer.no_display()
    if problem:
        raise ValueError(f"{problem}; {viewer.alternatives(args.recordings)}")
    proc = viewer.spawn(argv)
    code = viewer.exited_early(proc)
    if code is not None:
        raise ValueError(
            f"the rerun viewer exited at once (exit code {code}); "
            f"{viewer.alternatives(args.recordings)}"
        )
    print(f"viewer    pid {proc.pid}: {' '.join(argv)}")
    return 0
