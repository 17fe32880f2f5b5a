"""Learning-core cost: basis growth + value learning on synthetic transitions, and a GSS tick.

Run: python benchmarks/learning_bench.py [--sizes 100000 1000000] [--ticks 2000].
Prints figures; asserts nothing. Peak memory is tracemalloc's (numpy allocations included).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from gss.learning.bases import BasisBank, GaussianBases
from gss.learning.selection import select_actions
from gss.learning.values import action_values, discount, learn_values

N_VARS, D = 113, 5


def synthetic(n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A damped 5-D random walk with failures when |s0| > 2.5 (−100, terminal)."""
    s = np.cumsum(rng.normal(scale=0.05, size=(n, D)), axis=0)
    s = np.tanh(s / 3) * 3
    sn = np.r_[s[1:], s[-1:]]
    term = np.abs(sn[:, 0]) > 2.5
    r = np.where(term, -100.0, 1.0 - 0.1 * s[:, 1] ** 2)
    return s, sn, r, term


def bench_training(n: int, rng: np.random.Generator) -> None:
    s, sn, r, term = synthetic(n, rng)
    tracemalloc.start()
    t0 = time.perf_counter()
    bases = GaussianBases(np.full(D, 0.5), threshold=0.3).fit(s)
    t1 = time.perf_counter()
    q, mass, it, ok = learn_values(s, sn, r, term, bases, discount(0.5))
    t2 = time.perf_counter()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(
        f"n={n:>8d}  bases={len(bases):>6d}  grow {t1 - t0:6.2f} s  values {t2 - t1:6.2f} s "
        f"({it} iterations, converged={ok})  peak {peak / 2**20:7.1f} MiB"
    )


def bench_tick(ticks: int, rng: np.random.Generator, n_bases: int) -> None:
    x0 = rng.normal(size=(20_000, D))
    proto = GaussianBases(np.full(D, 0.6), threshold=0.3, max_bases=n_bases).fit(x0)
    groups_v = [(rng.choice(N_VARS, D, replace=False), proto) for _ in range(105)]
    groups_b = [(rng.choice(N_VARS, D, replace=False), proto) for _ in range(35)]
    bank_v = BasisBank(groups_v, N_VARS)
    bank_b = BasisBank(groups_b, N_VARS)
    qv = rng.normal(size=bank_v.offsets[-1])
    rows = rng.normal(size=(bank_b.offsets[-1], 12))
    cost = np.empty((ticks, 4))
    for t in range(ticks):
        x = rng.normal(size=N_VARS) * 0.5
        a = time.perf_counter()
        f = bank_v.raw(x)
        tot = bank_v.group_sum(f)
        v = bank_v.group_sum(f * qv) / np.maximum(tot, 1e-300)
        sup = bank_v.group_max(f) >= 0.05
        va, formula = action_values(v.reshape(35, 3), sup.reshape(35, 3))
        b1 = time.perf_counter()
        fb = bank_b.raw(x)
        brow = (
            bank_b.group_sum(fb[:, None] * rows) / np.maximum(bank_b.group_sum(fb), 1e-300)[:, None]
        )
        b2 = time.perf_counter()
        select_actions(va, brow, 12, omega=0.5)
        b3 = time.perf_counter()
        cost[t] = (b1 - a, b2 - b1, b3 - b2, b3 - a)
    print(f"tick ({len(proto)} bases per function; 105 value fns + 35 mapping nets):")
    for k, name in enumerate(["values 105 pairs", "rows 35 actions", "selection", "total"]):
        med, p99 = np.median(cost[:, k]) * 1e3, np.percentile(cost[:, k], 99) * 1e3
        print(f"  {name:18s} median {med:6.3f} ms   p99 {p99:6.3f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--tick-bases", type=int, default=300)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    for n in args.sizes:
        bench_training(n, rng)
    bench_tick(args.ticks, rng, args.tick_bases)


if __name__ == "__main__":
    main()
