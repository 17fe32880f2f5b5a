"""A small peer process for the Zenoh tests (run as a script, never imported by pytest).

Roles:
  echo    answer every robot/sensors(k) with robot/command(k) carrying the same joint_pos
  listen  count robot/command messages; declare its token only once ``--wait-for`` is seen,
          so that the test knows a direct (gossip) link to that node exists
  noclose open a bus with a callback subscriber and return without closing it (exit test)
Both long-lived roles publish sim/status/<name> every 50 ms (ticks, rejected) and exit when
their parent is gone or after ``--lifetime`` seconds, so a crashed test leaves nothing behind.
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
import time

import numpy as np

from gss import schema
from gss.transport.bus import TypedSubscriber
from gss.transport.zenoh_bus import ZenohBus


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("role", choices=["echo", "listen", "noclose"])
    ap.add_argument("--name", default="echo")
    ap.add_argument("--listen", action="append", default=None)
    ap.add_argument("--connect", action="append", default=None)
    ap.add_argument("--wait-for", default=None)
    ap.add_argument("--lifetime", type=float, default=60.0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(name)s %(levelname)s %(message)s")
    parent = os.getppid()

    bus = ZenohBus(listen=args.listen, connect=args.connect, lease_s=1.0)
    if args.role == "noclose":
        bus.subscribe("robot/sensors", lambda key, payload: None)
        bus.watch_liveliness(lambda name, alive: None)
        print("returning without close", flush=True)
        return

    with bus:
        if args.role == "echo":
            sub = TypedSubscriber(bus, schema.SENSORS, name=args.name)
            bus.declare_liveliness(args.name)
        else:
            sub = TypedSubscriber(bus, schema.COMMAND, name=args.name)
            seen = threading.Event()
            bus.watch_liveliness(lambda n, alive: alive and n == args.wait_for and seen.set())
            if args.wait_for:
                seen.wait(args.lifetime)
            bus.declare_liveliness(args.name)
        run(bus, sub, args, parent)


def run(bus: ZenohBus, sub: TypedSubscriber, args: argparse.Namespace, parent: int) -> None:
    deadline = time.monotonic() + args.lifetime
    next_status = 0.0
    counted = 0
    last_tick = 0
    cmd = schema.COMMAND.zeros()
    while time.monotonic() < deadline and os.getppid() == parent:
        msg = sub.get(timeout=0.01)
        if msg is not None:
            last_tick = msg.tick
            if args.role == "echo":
                cmd[schema.COMMAND.slices["joint_pos"]] = msg["joint_pos"]
                cmd[schema.COMMAND.slices["joint_vel"]] = np.nan_to_num(msg["ft_left"]).repeat(2)
                bus.publish_msg(schema.COMMAND, msg.tick, msg.sim_time, cmd)
                counted += 1
            elif msg.tick >= 1:
                counted += 1
        now = time.monotonic()
        if now >= next_status:
            next_status = now + 0.05
            status = {"late_commands": 0.0, "ticks": counted, "rejected": sub.rejected}
            status["lost_peer"] = status["longest_late"] = 0.0
            bus.publish_msg(schema.STATUS, last_tick, 0.0, status, key=f"sim/status/{args.name}")


if __name__ == "__main__":
    main()
