"""Controller tick cost (median, p99) for each family, on a moving platform state.

Run: python benchmarks/controller_bench.py [--ticks 2000]. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gss.catalog import FAMILIES
from gss.episode.factory import make_controller
from platform_sim.motion import generate_motion


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ticks", type=int, default=2000)
    args = ap.parse_args()
    traj = generate_motion("table9-row1", np.random.default_rng(0), args.ticks * 0.005, 0.005)
    print(f"{'controller':12s}{'median µs':>12s}{'p99 µs':>10s}")
    for name in [f"{f}2" for f in FAMILIES] + ["track2"]:
        ctrl = make_controller(name)
        cost = np.empty(args.ticks)
        for k in range(args.ticks):
            start = time.perf_counter()
            ctrl.command(traj.pose[k], traj.vel[k], traj.acc[k])
            cost[k] = time.perf_counter() - start
        print(f"{name:12s}{np.median(cost) * 1e6:12.0f}{np.percentile(cost, 99) * 1e6:10.0f}")


if __name__ == "__main__":
    main()
