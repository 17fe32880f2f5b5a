"""`gss replay`: a recording's inputs to a stabilizer, its commands against the recorded ones."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gss.run_config import RunConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="re-publish a recording's platform and sensor streams to a stabilizer and compare "
        "its commands with the recorded ones",
        description="Publish platform/state and robot/sensors of each recorded tick (the "
        "recorded values, ticks and times) on a bus, run a stabilizer against them (the "
        "recording's controller unless --controller) and print the largest difference between "
        "its commands and the recorded commands.",
    )
    p.add_argument("recording", type=Path, metavar="RRD")
    p.add_argument("--controller", default=None, help="another controller than the recorded one")
    p.add_argument("--bus", choices=("inprocess", "zenoh"), default="inprocess")
    p.add_argument("--port", type=int, default=None, help="Zenoh port on 127.0.0.1 (default: free)")
    p.add_argument(
        "--external",
        action="store_true",
        help="wait for a `gss node stabilizer` to connect instead of running one",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="at the recorded pace (200 Hz) instead of lock-step, as fast as possible",
    )
    p.add_argument("--timeout", type=float, default=2.0, help="s to wait for each command")
    p.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="exit 1 when a command differs by more than this (default: report only)",
    )
    p.add_argument("--view", action="store_true", help="also open the recording in the viewer")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="with --view: print the viewer command instead of running it",
    )
    p.set_defaults(func=_run)


def _endpoint(endpoint: str, cfg: RunConfig) -> None:
    import tempfile

    config = Path(tempfile.mkdtemp(prefix="gss-replay-")) / "config.toml"
    config.write_text(cfg.to_toml())
    print(
        f"replay    waiting for a stabilizer on {endpoint}, e.g.\n"
        f"          gss node stabilizer --config {config} --connect {endpoint}",
        flush=True,
    )


def _run(args: argparse.Namespace) -> int:
    from gss.cosim.replay import replay
    from gss.recording import viewer

    if args.view:
        argv = viewer.view_command([args.recording])
        if args.dry_run:
            print(" ".join(argv))
        else:
            viewer.spawn(argv)
    try:
        r = replay(
            args.recording,
            controller=args.controller,
            bus=args.bus,
            realtime=args.realtime,
            port=args.port,
            external=args.external,
            timeout=args.timeout,
            on_endpoint=_endpoint,
        )
    except TimeoutError as err:
        print(f"gss replay: {err}", file=sys.stderr)
        return 1
    print(
        f"replay    {r.recording}: {r.ticks} ticks to {r.controller} over {args.bus} "
        f"({'real time' if args.realtime else 'lock-step'}) in {r.wall_s:.2f} s"
    )
    print(f"compared  {r.compared} commands, {r.missing} missing")
    for name, d in r.max_diff.items():
        print(f"max diff  {name}: {d:.3g}")
    if r.first_diff_tick is not None:
        print(f"first     difference at tick {r.first_diff_tick}")
    print(f"result    {'IDENTICAL' if r.identical else f'max |command diff| {r.max_abs:.3g}'}")
    if r.compared == 0:
        print("gss replay: no command could be compared", file=sys.stderr)
        return 1
    if args.tolerance is not None and not (r.max_abs <= args.tolerance and r.missing == 0):
        return 1
    return 0
