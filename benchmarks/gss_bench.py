"""Cost of the learned stabilizer: its tick (median, p99, parts) and training per 10⁶ transitions.

Run: python benchmarks/gss_bench.py [--model M.npz] [--selection S] [--data DIR] [--scale 1e6]
Prints figures; asserts nothing. The tick is timed inside a real in-process episode; training is
timed on the recordings under --data, optionally tiled to --scale transitions (tiling repeats
episodes, so it measures cost, not learning).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning import stabilizer as st
from gss.learning.model import GssModel


def bench_tick(model_path: str | None, duration: float, selection: str) -> None:
    model = GssModel.load(model_path)
    parts: dict[str, list[float]] = {"values": [], "scores": [], "selection": [], "tick": []}
    orig_values, orig_select = GssModel.action_values, st.GlobalStabilizer._best_controller
    orig_scores = st.GlobalStabilizer._scores

    def timed_scores(*a, **k):  # Eq. 16 sums, or the controller values with selection=options
        t = time.perf_counter()
        out = orig_scores(*a, **k)
        parts["scores"].append(time.perf_counter() - t)
        return out

    def timed_values(self, x):
        a = time.perf_counter()
        out = orig_values(self, x)
        parts["values"].append(time.perf_counter() - a)
        return out

    def timed_select(*a, **k):  # the rules on top of the scores (margin, dwell, floor)
        t = time.perf_counter()
        out = orig_select(*a, **k)
        parts["selection"].append(time.perf_counter() - t)
        return out

    orig_cmd = st.GlobalStabilizer.command

    def timed_cmd(self, *a, **k):
        t = time.perf_counter()
        out = orig_cmd(self, *a, **k)
        parts["tick"].append(time.perf_counter() - t)
        return out

    GssModel.action_values, st.GlobalStabilizer._best_controller = timed_values, timed_select
    st.GlobalStabilizer.command, st.GlobalStabilizer._scores = timed_cmd, timed_scores
    try:
        path = model_path or "(embedded)"
        name = (f"gss:{model_path}" if model_path else "gss") + f"?selection={selection}"
        res = run_episode(EpisodeSpec("table9-row1", 1, duration, controller=name))
    finally:
        GssModel.action_values, st.GlobalStabilizer._best_controller = orig_values, orig_select
        st.GlobalStabilizer.command, st.GlobalStabilizer._scores = orig_cmd, orig_scores
    print(f"model {path}: {len(model.pairs)} value functions, {model.values.offsets[-1]} bases")
    print(
        f"episode {res.ticks} ticks, {res.wall_time:.1f} s wall "
        f"({res.wall_time / (res.ticks * 0.005):.2f} s per simulated s)"
    )
    for k, v in parts.items():
        if not v:
            continue
        v = np.array(v) * 1e3
        print(f"  {k:10s} median {np.median(v):6.3f} ms   p99 {np.percentile(v, 99):6.3f} ms")


def bench_training(data: str, scale: float) -> None:
    from gss.data.sources import concat, load_transitions
    from gss.learning.train import train

    tr = load_transitions([data])
    n0 = len(tr)
    if scale > n0:
        k = int(np.ceil(scale / n0))
        tr = concat([tr] * k)
    tracemalloc.start()
    t = time.perf_counter()
    model = train(tr)
    wall = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    per = 1e6 / len(tr)
    print(
        f"training on {len(tr)} transitions ({n0} distinct): {wall:.1f} s, peak "
        f"{peak / 2**20:.0f} MiB → {wall * per / 60:.1f} min per 10⁶ transitions "
        f"(linear scaling); {model.values.offsets[-1]} value bases"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--selection", default="controllers", choices=st.SELECTIONS)
    ap.add_argument("--data", default=None, help="recordings to time training on")
    ap.add_argument("--scale", type=float, default=0.0, help="tile the data to this many rows")
    args = ap.parse_args()
    bench_tick(args.model, args.duration, args.selection)
    if args.data:
        bench_training(args.data, args.scale)


if __name__ == "__main__":
    main()
