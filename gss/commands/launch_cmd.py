"""`gss launch`: one co-simulation episode, four node processes over Zenoh (or one process)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from gss.catalog import CONTROL_DT, IMPACTS
from gss.commands.options import add_command_delay
from gss.run_config import BUSES, MODES, load_config

if TYPE_CHECKING:
    from gss.cosim.launch import LaunchResult


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "launch",
        help="run one co-simulation episode: platform, plant, stabilizer and recorder nodes",
        description="Start the platform, plant, stabilizer and recorder nodes (separate processes "
        "over Zenoh on 127.0.0.1, or one process with --bus inprocess), run one episode, and "
        "write its recording. Options override the config file, which overrides the defaults.",
    )
    p.add_argument("--config", type=Path, default=None, help="run configuration (TOML)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds")
    p.add_argument("--seed", type=int, default=None, help="episode seed")
    p.add_argument(
        "--controller",
        default=None,
        help="TC1 … FB3, track1..3, fixed (default), switch, gss (the embedded model) or "
        "gss:MODEL (a model file)",
    )
    p.add_argument("--motion", default=None, help="double, single or stepping")
    p.add_argument("--preset", default=None, help="platform preset (gss platform --list)")
    p.add_argument("--impact", choices=IMPACTS, default=None, help="impact perturbations")
    p.add_argument("--mode", choices=MODES, default=None, help="lockstep or realtime (200 Hz)")
    p.add_argument("--bus", choices=BUSES, default=None, help="zenoh processes or inprocess")
    p.add_argument(
        "--watchdog",
        type=float,
        default=None,
        help="real time: s of consecutive late commands that stop the run (default 0.02; 0: off)",
    )
    p.add_argument(
        "--no-pin-cores",
        dest="pin_cores",
        action="store_const",
        const=False,
        default=None,
        help="leave the plant and the stabilizer to the OS instead of a core each (for several "
        "runs side by side)",
    )
    p.add_argument(
        "--no-rt-priority",
        dest="rt_priority",
        action="store_const",
        const=0,
        default=None,
        help="real time: keep the plant and the stabilizer in the normal scheduler (default: "
        "SCHED_FIFO priority run.rt_priority where the OS allows it)",
    )
    add_command_delay(p, None)
    p.add_argument(
        "--plant",
        default=None,
        help="pybullet (default) or serial:PORT: a robot (or gss emulate) on a serial link",
    )
    p.add_argument("--out", type=Path, default=None, help="run folder (default recordings/run-…)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        default=None,
        help="replace the episode's recording if the run folder already has one",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    view = p.add_mutually_exclusive_group()
    view.add_argument(
        "--view",
        action="store_true",
        help="stream the run live to a rerun viewer started on this machine",
    )
    view.add_argument(
        "--connect",
        default=None,
        metavar="URL",
        help="stream the run live to a running rerun viewer (a port or a "
        "rerun+http://HOST:PORT/proxy URL)",
    )
    p.add_argument(
        "--viewer-port",
        type=int,
        default=None,
        help="port of the viewer --view starts (default 9876)",
    )
    p.set_defaults(func=_run)


def viewer_url(args: argparse.Namespace) -> str | None:
    """The live viewer's URL: --connect's, or that of the viewer --view starts now."""
    from gss.recording import viewer

    if args.connect:
        return viewer.grpc_url(int(args.connect)) if args.connect.isdigit() else args.connect
    if not args.view:
        return None
    port = args.viewer_port or viewer.DEFAULT_PORT
    proc = viewer.spawn(viewer.live_command(port))
    print(f"viewer    pid {proc.pid} on port {port}", file=sys.stderr)
    url = viewer.grpc_url(port)
    if not viewer.wait_reachable(url):
        print(
            f"gss launch: the viewer is not listening on {url}; recording without live view",
            file=sys.stderr,
        )
    return url


def _run(args: argparse.Namespace) -> int:
    from gss.cosim.launch import install_interrupt_handlers, launch, preflight, resolve_out

    cfg = load_config(args.config).with_values(
        episode__duration=args.duration,
        episode__seed=args.seed,
        episode__controller=args.controller,
        episode__motion=args.motion,
        episode__preset=args.preset,
        episode__impact=args.impact,
        episode__command_delay=args.command_delay,
        run__mode=args.mode,
        run__watchdog=args.watchdog,
        run__pin_cores=args.pin_cores,
        run__rt_priority=args.rt_priority,
        run__bus=args.bus,
        run__plant=args.plant,
        run__out=None if args.out is None else str(args.out),
        run__overwrite=args.overwrite,
    )
    cfg = resolve_out(cfg)
    preflight(cfg)  # before the bar and the viewer: a bad argument is one line and nothing else
    url = viewer_url(args)
    install_interrupt_handlers()
    label = f"{cfg.run.bus} {cfg.run.mode}"
    bar = None
    if not args.no_progress:
        bar = tqdm(total=0, unit="tick", desc=label, leave=False)

    def progress(tick: int, n: int) -> None:
        assert bar is not None
        bar.total = n
        bar.update(tick - bar.n)

    told: list[str] = []

    def notice(text: str) -> None:
        """What the launcher waits for while no tick has run ("" once the episode runs); the
        bar shows each change, a log without the bar gets the first one only."""
        if bar is not None:
            bar.set_description(f"{label}: {text}" if text else label)
        elif text and not told:
            told.append(text)
            print(f"gss launch: {text}", file=sys.stderr)

    try:
        result = launch(cfg, progress if bar is not None else None, viewer_url=url, notice=notice)
    finally:
        if bar is not None:
            bar.close()
    print_report(result)
    return result.exit_code


def cpu_line(cpu_ms: dict[str, float]) -> str:
    """CPU per tick by process, their sum and the cores there are for it: when the sum over
    the cores exceeds the period, the processes wait for each other's CPU (docs/timing.md)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    parts = ", ".join(f"{name} {ms:.2f}" for name, ms in cpu_ms.items())
    total = sum(cpu_ms.values())
    return f"ms per tick {parts}; {total:.2f} ms on {cores} core{'s' if cores != 1 else ''}"


def print_report(r: LaunchResult) -> None:
    """The recording's path and a short summary; problems go to stderr as well."""
    s = r.summary
    for message in r.messages:
        print(f"gss launch: {message}", file=sys.stderr)
    if s.get("aborted"):
        verdict = f"ABORTED ({s['aborted']})"
    elif s.get("success") is False:
        verdict = f"FELL at {s['failure_time']:.3f} s ({s['failure_reason']})"
    elif s.get("success"):
        verdict = "stood"
    else:
        verdict = "unknown"
    sim = s.get("ticks", r.ticks) * CONTROL_DT
    rate = f"{r.ticks_per_s:.0f} ticks/s" if r.run_s > 0 else "n/a ticks/s"
    rejected = s.get("rejected", {})
    exists = r.recording.is_file()
    print(f"recording {r.recording if exists else 'none (no file was written)'}")
    print(f"result    {verdict}")
    print(
        f"ticks     {s.get('ticks', r.ticks)} ({sim:.2f} s simulated) in {r.wall_s:.2f} s wall, "
        f"{rate} ({s.get('mode', '?')}, {s.get('bus', '?')})"
    )
    late = s.get("late_commands", 0)
    streak = f" (longest run {s.get('longest_late', 0)} ticks)" if late else ""
    print(f"late      {late} late commands{streak}")
    print(
        "rejected  "
        + (", ".join(f"{k} {v}" for k, v in rejected.items()) if rejected else "none counted")
    )
    if r.cpu_ms:
        print(f"cpu       {cpu_line(r.cpu_ms)}")
    if exists:
        print(f"view      gss view {r.recording}")
