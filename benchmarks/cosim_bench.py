"""Co-simulation cost: lock-step ticks/s over Zenoh (4 processes) and in-process, and the
late-command fraction of a real-time run at 200 Hz, side by side with bare plant stepping, and
each process's CPU per tick (the sum over the cores bounds the lock-step rate).

Run: python benchmarks/cosim_bench.py [--duration 10] [--realtime 60] [--seed 0] [--controller gss]
[--no-pin-cores] [--no-rt-priority] [--slower F] (F > 1: every figure on cores F times slower,
emulated by a real-time load on each core: benchmarks/slower_cores.py).
Prints figures; asserts nothing. Targets (docs/timing.md): at most 0.5 % late commands in real
time, Zenoh lock-step at least 0.6x the bare plant, the stabilizer in its node at most 1.3x its
in-process compute.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from slower_cores import LOAD_PRIORITY, SlowerCores

from gss.commands.launch_cmd import cpu_line
from gss.cosim.launch import LaunchResult, launch
from gss.run_config import RunConfig
from robot_io.pybullet_plant import PybulletPlant


def bare_plant_ticks_per_s(seconds: float) -> float:
    """The physics alone: the plant stepping the nominal posture on a still platform."""
    with PybulletPlant() as plant:
        plant.reset(np.random.default_rng(0))
        z = np.zeros(6)
        n = round(seconds / plant.config.control_dt)
        t0 = time.perf_counter()
        for _ in range(n):
            plant.step(plant.nominal_posture, None, z, z, z)
        return n / (time.perf_counter() - t0)


def run(out: Path, name: str, **values: object) -> LaunchResult:
    cfg = RunConfig().with_values(run__out=str(out / name), **values)
    result = launch(cfg)
    if result.exit_code != 0:
        raise SystemExit(f"{name}: launch failed: {result.messages} {result.summary}")
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s of lock-step runs")
    ap.add_argument("--realtime", type=float, default=60.0, help="s of the real-time run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="table9-row1")
    ap.add_argument(
        "--controller",
        default="fixed",
        help="the stabilizer node's controller (fixed: the transport alone; gss: a real load)",
    )
    ap.add_argument(
        "--watchdog",
        type=float,
        default=0.0,
        help="run.watchdog of the real-time run (default 0: off, so every late tick is counted)",
    )
    ap.add_argument(
        "--no-pin-cores",
        action="store_true",
        help="run.pin_cores = false: the plant and the stabilizer left to the OS",
    )
    ap.add_argument(
        "--no-rt-priority",
        action="store_true",
        help="run.rt_priority = 0: the real-time run's plant and stabilizer in the normal "
        "scheduler",
    )
    ap.add_argument(
        "--slower",
        type=float,
        default=1.0,
        help="run everything on cores this many times slower (a SCHED_FIFO duty-cycle load on "
        "each core; needs root or CAP_SYS_NICE)",
    )
    args = ap.parse_args()
    episode = {
        "episode__seed": args.seed,
        "episode__preset": args.preset,
        "episode__controller": args.controller,
        "run__pin_cores": not args.no_pin_cores,
    }
    rt_priority = 0 if args.no_rt_priority else RunConfig().run.rt_priority
    if args.slower > 1 and rt_priority >= LOAD_PRIORITY:
        raise SystemExit(f"--slower needs run.rt_priority below {LOAD_PRIORITY}")

    slower = SlowerCores(args.slower)
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp, slower:
        out = Path(tmp)
        bare = bare_plant_ticks_per_s(min(args.duration, 5.0))
        local = run(
            out, "inprocess", run__bus="inprocess", episode__duration=args.duration, **episode
        )
        zenoh = run(out, "zenoh", run__bus="zenoh", episode__duration=args.duration, **episode)
        rt = run(
            out, "realtime", run__bus="zenoh", run__mode="realtime",
            run__watchdog=args.watchdog, episode__duration=args.realtime,
            run__rt_priority=rt_priority, **episode,
        )  # fmt: skip

    late = rt.summary["late_commands"]
    ticks = rt.summary["ticks"]
    print(
        f"co-simulation, {args.duration:g} s simulated lock-step, preset {args.preset}, "
        f"controller {args.controller}, "
        f"{'cores left to the OS' if args.no_pin_cores else 'plant and stabilizer on a core each'}"
        f"{'' if rt_priority else ', real time without a real-time priority'}"
        f"; {slower.describe()}"
    )
    print(f"{'':34s}{'ticks/s':>10s}{'wall s':>9s}{'start-up s':>12s}")
    print(f"{'bare plant stepping (no bus)':34s}{bare:10.0f}")
    for label, r in (("in-process bus, 4 nodes", local), ("Zenoh, 4 processes", zenoh)):
        print(f"{label:34s}{r.ticks_per_s:10.0f}{r.wall_s:9.2f}{r.wall_s - r.run_s:12.2f}")
    print(
        f"{'real-time 200 Hz, Zenoh':34s}{rt.ticks_per_s:10.0f}{rt.wall_s:9.2f}"
        f"{rt.wall_s - rt.run_s:12.2f}"
    )
    print("stabilizer compute per tick (estimator + controller), ms:")
    for label, r in (("in-process", local), ("Zenoh node, lock-step", zenoh), ("real time", rt)):
        if r.compute_ms:
            print(f"  {label:24s} median {r.compute_ms[0]:6.3f}   p99 {r.compute_ms[1]:6.3f}")
    if local.compute_ms and zenoh.compute_ms:
        print(f"  node / in-process median ratio {zenoh.compute_ms[0] / local.compute_ms[0]:.2f}")
    print("CPU per tick, every thread of each process (ms):")
    for label, r in (("in-process", local), ("Zenoh lock-step", zenoh), ("real time", rt)):
        if r.cpu_ms:
            print(f"  {label:24s} {cpu_line(r.cpu_ms)}")
    if zenoh.cpu_ms:
        cores = len(os.sched_getaffinity(0))
        bound = 1e3 * cores / sum(zenoh.cpu_ms.values())
        print(
            f"  Zenoh lock-step: at most {bound:.0f} ticks/s while the processes share "
            f"{cores} cores ({bound / bare:.2f}x the bare plant; measured {zenoh.ticks_per_s:.0f})"
        )
    print(f"Zenoh lock-step / bare plant ticks/s {zenoh.ticks_per_s / bare:.2f}")
    print(
        f"real-time {args.realtime:g} s: {late} late commands of {ticks} ticks "
        f"({100 * late / max(ticks, 1):.2f} %), longest run {rt.summary['longest_late']} ticks"
    )


if __name__ == "__main__":
    main()
