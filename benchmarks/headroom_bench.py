"""Cost of `gss headroom`: a cursor's tick against `run_episode`'s, a save and a load, one
rollout, and what a branch point and a cell cost from there.

Run: python benchmarks/headroom_bench.py [--motion double] [--ticks 600]. Prints figures;
asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gss.episode.branching import EpisodeCursor
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.studies.headroom import HeadroomJob, Rollouts
from platform_sim.futures import branch
from robot_io.pybullet_plant import PlantConfig, PybulletPlant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--motion", default="double")
    ap.add_argument("--ticks", type=int, default=800, help="episode ticks (at least 600)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if args.ticks < 600:
        ap.error("--ticks must be at least 600: a rollout starts at tick 100 and runs 461")
    lead = {"double": 0.0}.get(args.motion, 3.0)
    spec = EpisodeSpec(
        "sim-tilt",
        1000,
        args.ticks * 0.005 - lead if lead else args.ticks * 0.005,
        controller="TC1",
        motion=args.motion,
    )
    plant = PybulletPlant(PlantConfig(sensor_noise=True))

    t = time.perf_counter()
    ref = run_episode(spec, plant=plant, estimate=False)
    per_episode = (time.perf_counter() - t) / max(ref.ticks, 1)

    cursor = EpisodeCursor(spec, plant)
    t = time.perf_counter()
    while not cursor.done:
        cursor.advance()
    per_cursor = (time.perf_counter() - t) / max(cursor.k, 1)

    cursor = EpisodeCursor(spec, plant)
    for _ in range(min(100, cursor.n - 1)):
        cursor.advance()
    saves, loads, futures, rollouts = [], [], [], []
    job = HeadroomJob(spec, ("TC2",))
    ro = Rollouts(job, plant)
    for i in range(args.repeats):
        t = time.perf_counter()
        saved = cursor.save()
        saves.append(time.perf_counter() - t)
        t = time.perf_counter()
        fut = branch(cursor.traj, cursor.k, np.random.default_rng(i))
        futures.append(time.perf_counter() - t)
        t = time.perf_counter()
        ro.other.load(saved, "TC2", fut)
        loads.append(time.perf_counter() - t)
        t = time.perf_counter()
        ro._rollout("TC1")
        rollouts.append(time.perf_counter() - t)
        plant.restore(saved.plant)
        cursor.discard(saved)
    plant.close()

    ms = 1e3
    roll = float(np.median(rollouts))
    print(f"motion {args.motion}, {ref.ticks} ticks, rollout horizon {ro.horizon} ticks")
    print(
        f"tick: run_episode {per_episode * ms:.2f} ms, cursor {per_cursor * ms:.2f} ms "
        f"(cursor / run_episode {per_cursor / per_episode:.2f})"
    )
    print(
        f"save {np.median(saves) * ms:.2f} ms, future {np.median(futures) * ms:.2f} ms, "
        f"load {np.median(loads) * ms:.2f} ms, rollout {roll:.2f} s "
        f"({roll / ro.horizon * ms:.2f} ms per rollout tick)"
    )
    for rows in (7, 9, 18):
        point = rows * job.futures * roll
        print(
            f"a branch point with {rows} controllers x {job.futures} futures: {point:.0f} s; "
            f"a 20 s episode every 1 s (19 points): {19 * point / 60:.0f} min of one core"
        )


if __name__ == "__main__":
    main()
