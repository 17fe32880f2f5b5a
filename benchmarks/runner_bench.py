"""Batch throughput: episodes/s on 1 and 2 local workers and on a local 2-CPU Ray instance.

Run: python benchmarks/runner_bench.py [--episodes 12] [--duration 2]
Efficiency per worker = (episodes/s) / workers × (one episode's time in this process).
Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import time

from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.studies.evaluate import _run_one
from gss.studies.runner import Task, run_tasks


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    specs = [
        EpisodeSpec("table9-row1", 100 + i, args.duration, controller="TB2")
        for i in range(args.episodes)
    ]
    t = time.perf_counter()
    run_episode(specs[0])
    single = time.perf_counter() - t
    print(f"one episode in this process: {single:.2f} s ({args.duration} s simulated)")

    def measure(label: str, workers: int, **kw) -> None:
        tasks = [Task(f"{label}-{s.seed}", s) for s in specs]
        t0 = time.perf_counter()
        n = sum(1 for _ in run_tasks(tasks, _run_one, workers=workers, **kw))
        wall = time.perf_counter() - t0
        rate = n / wall
        print(
            f"{label:10s} {rate:5.2f} episodes/s, efficiency per worker "
            f"{rate / workers * single:4.2f}"
        )

    measure("local x1", 1)
    measure("local x2", 2)
    import ray

    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
        configure_logging=False,
    )
    try:
        measure("ray x2", 2, address="local")
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
