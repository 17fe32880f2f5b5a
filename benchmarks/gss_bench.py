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
from gss.estimation import Estimator
from gss.learning import stabilizer as st
from gss.learning.model import GssModel


def _timed_episode(spec: EpisodeSpec, short_cut: bool) -> dict:
    """Per-tick times (s) of the stabilizer's parts over one in-process episode."""
    parts: dict[str, list[float]] = {
        k: [] for k in ("estimator", "tick", "values", "scores", "selection", "keep", "kept")
    }
    est_update = Estimator.update

    def wrap(fn, key):
        def timed(*a, **k):
            t = time.perf_counter()
            out = fn(*a, **k)
            parts[key].append(time.perf_counter() - t)
            if key == "keep":
                parts["kept"].append(out is not None)
            return out

        return timed

    keep = st.GlobalStabilizer._keep_current if short_cut else (lambda self, *a: None)
    patches = [
        (GssModel, "action_values", wrap(GssModel.action_values, "values")),
        (GssModel, "level_values", wrap(GssModel.level_values, "values")),
        (st.GlobalStabilizer, "_scores", wrap(st.GlobalStabilizer._scores, "scores")),  # Eq. 16
        # the rules on top of the scores (margin, dwell, floor)
        (
            st.GlobalStabilizer,
            "_best_controller",
            wrap(st.GlobalStabilizer._best_controller, "selection"),
        ),
        (st.GlobalStabilizer, "command", wrap(st.GlobalStabilizer.command, "tick")),
        (st.GlobalStabilizer, "_keep_current", wrap(keep, "keep")),
        (Estimator, "update", wrap(est_update, "estimator")),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    for obj, name, fn in patches:
        setattr(obj, name, fn)
    try:
        run_episode(spec)
    finally:
        for obj, name, fn in saved:
            setattr(obj, name, fn)
    parts.pop("keep", None)
    return parts


def bench_tick(
    model_path: str | None, duration: float, selection: str, preset: str, motion: str
) -> None:
    """The stabilizer's tick with the short cut (only the kept controller's values) and
    without it (every value function each tick), the same episode, side by side."""
    model = GssModel.load(model_path)
    name = (f"gss:{model_path}" if model_path else "gss") + f"?selection={selection}"
    spec = EpisodeSpec(preset, 1001, duration, controller=name, motion=motion)
    print(
        f"model {model_path or '(embedded)'}: {len(model.pairs)} value functions, "
        f"{model.values.offsets[-1]} bases; {motion} on {preset}, {duration:g} s"
    )
    runs: dict[str, list[dict]] = {"full": [], "short cut": []}
    for _ in range(2):  # alternately, so a slow spell of the machine hits both
        runs["full"].append(_timed_episode(spec, False))
        runs["short cut"].append(_timed_episode(spec, True))
    print(f"{'ms per tick':22s} {'full':>17s} {'short cut':>17s}   ratio of medians")
    for key in ("estimator", "tick", "values", "scores", "selection"):
        cells, meds, counts = [], [], []
        for label in ("full", "short cut"):
            v = np.concatenate([np.asarray(r[key]) for r in runs[label]]) * 1e3
            if len(v) == 0:
                cells.append(f"{'–':>17s}")
                meds.append(np.nan)
                continue
            meds.append(np.median(v))
            cells.append(f"{np.median(v):6.3f} (p99 {np.percentile(v, 99):5.2f})")
            counts.append(len(v))
        ratio = meds[1] / meds[0] if meds[0] > 0 else np.nan
        calls = "/".join(str(c) for c in counts)
        print(f"  {key:20s} {cells[0]} {cells[1]}   {ratio:5.2f}   ({calls} calls)")
    for label in ("full", "short cut"):
        both = [  # the estimator also runs at the last tick, which commands nothing
            np.asarray(r["estimator"][: len(r["tick"])]) + np.asarray(r["tick"])
            for r in runs[label]
        ]
        v = np.concatenate(both) * 1e3
        kept = np.concatenate([np.asarray(r["kept"], float) for r in runs[label]])
        print(
            f"  stabilizer ({label}): estimator + tick median {np.median(v):.3f} ms, "
            f"p99 {np.percentile(v, 99):.3f} ms; short cut on {kept.mean():.0%} of ticks"
        )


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
    ap.add_argument("--preset", default="table9-row1")
    ap.add_argument("--motion", default="double")
    ap.add_argument("--data", default=None, help="recordings to time training on")
    ap.add_argument("--scale", type=float, default=0.0, help="tile the data to this many rows")
    args = ap.parse_args()
    bench_tick(args.model, args.duration, args.selection, args.preset, args.motion)
    if args.data:
        bench_training(args.data, args.scale)


if __name__ == "__main__":
    main()
