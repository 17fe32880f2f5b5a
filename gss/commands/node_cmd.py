"""`gss node <name>`: one co-simulation node in its own process, on a Zenoh session.

The launcher starts these; the command line names the node, so ``ps`` shows which is which.
A node leaves by itself when its parent or the launcher's liveliness token goes away (and on
SIGTERM/SIGINT), so a killed launcher never leaves children behind.
"""

from __future__ import annotations

import argparse
import logging
import os
import resource
import signal
import sys
import time
from pathlib import Path

from gss.nodes import EXIT_STOPPED, LAUNCHER, NODE_NAMES, Node, Peers, make_node, reason_file
from gss.nodes.scheduling import apply_hints, freeze_heap
from gss.parent_death import die_with_parent
from gss.run_config import RunConfig, load_config

POLL_S = 0.05


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "node",
        help="run one co-simulation node over Zenoh (gss launch starts these)",
        description="Run one node of the co-simulation on a Zenoh peer session on 127.0.0.1.",
    )
    p.add_argument("name", choices=NODE_NAMES, help="which node")
    p.add_argument("--config", type=Path, default=None, help="run configuration (TOML)")
    p.add_argument("--listen", action="append", default=None, help="e.g. tcp/127.0.0.1:7447")
    p.add_argument("--connect", action="append", default=[], help="a peer's endpoint (the hub)")
    p.add_argument("--parent-pid", type=int, default=None, help="exit when this parent is gone")
    p.add_argument(
        "--launcher-token",
        default=None,
        help=f"exit when this liveliness token (e.g. {LAUNCHER}) goes",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from robot_io.serial_plant import SerialPlantError

    cfg = load_config(args.config)
    try:
        code = serve(
            args.name, cfg, args.listen, args.connect, args.parent_pid, args.launcher_token
        )
    except SerialPlantError as err:  # no robot on the port: say so, no traceback
        print(f"gss node {args.name}: {err}", file=sys.stderr)
        _leave_reason(cfg, args.name, str(err))
        code = 1
    # Everything is written and the session is closed; skip the interpreter's teardown of
    # pybullet and pinocchio (0.2-0.3 s), so a node is gone as soon as its work is done.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def serve(
    name: str,
    cfg: RunConfig,
    listen: list[str] | None,
    connect: list[str],
    parent_pid: int | None = None,
    launcher_token: str | None = None,
) -> int:
    """Run node ``name`` until it is done or told to stop; returns its exit code."""
    from gss.transport.zenoh_bus import ZenohBus

    die_with_parent()
    if parent_pid is not None and os.getppid() != parent_pid:
        return EXIT_STOPPED  # the parent died before we could ask to follow it
    rt = cfg.run.rt_priority if cfg.run.mode == "realtime" else 0
    hints = apply_hints(name, cfg.run.pin_cores, rt)
    if hints:
        print(f"{name}: scheduling {', '.join(hints)}", file=sys.stderr)
    zc = cfg.zenoh
    with ZenohBus(listen=listen, connect=connect, lease_s=zc.lease, express=zc.express) as bus:
        node = make_node(name, bus, cfg)
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda s, f: node.stop(signal.Signals(s).name))
        # The stabilizer and the platform serve the plant: without it they have nothing to do.
        watched = {launcher_token, "plant" if name in ("platform", "stabilizer") else None}

        def on_lost(peer: str) -> None:
            if peer in watched:
                node.stop(f"{peer} went away")

        peers = Peers(bus, on_lost)
        node.start()
        freeze_heap()
        t0, cpu0 = time.monotonic(), time.process_time()
        try:
            while not node.done.is_set():
                node.poll(POLL_S)
                if parent_pid is not None and os.getppid() != parent_pid:
                    node.stop("parent died")
                if not _started(node, peers) and time.monotonic() - t0 > cfg.run.start_timeout:
                    node.stop("start-up timed out")
        finally:
            node.close()
            peers.undeclare()
    _report(node, time.monotonic() - t0, time.process_time() - cpu0)
    _leave_reason(cfg, name, node.reason)
    return node.exit_code


def _leave_reason(cfg: RunConfig, name: str, reason: str) -> None:
    """The node's own account of its end, for the launcher's result line (best effort)."""
    if cfg.run.out and reason:
        try:
            reason_file(cfg.run.out, name).write_text(reason)
        except OSError:
            pass


def _started(node: Node, peers: Peers) -> bool:
    """Whether the episode got going from this node's point of view."""
    return node.name == "plant" or peers.up("plant") or peers.was_lost("plant")


def _report(node: Node, wall: float, loop_cpu: float) -> None:
    """One line on stderr (the node's log) saying how it ended. `loop_cpu`: the process's CPU
    seconds (every thread, Zenoh's included) since its start-up ended; the launcher's summary
    gives it per tick (gss.cosim.launch.LaunchResult.cpu_ms)."""
    extra = ""
    run_wall = getattr(node, "run_wall", 0.0)
    if run_wall > 0:
        extra = f", {node.tick} ticks in {run_wall:.2f} s ({node.tick / run_wall:.0f} ticks/s)"
    compute = getattr(node, "compute_ms", None)
    if compute is not None:
        extra += ", compute median {:.3f} ms p99 {:.3f} ms".format(*compute())
    extra += f", loop cpu {loop_cpu:.3f} s"
    why = f" ({node.reason})" if node.reason else ""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(
        f"{node.name}: exit {node.exit_code}{why}{extra}, rejected {node.rejected}, "
        f"{wall:.1f} s wall, {usage.ru_utime + usage.ru_stime:.1f} s cpu",
        file=sys.stderr,
    )
