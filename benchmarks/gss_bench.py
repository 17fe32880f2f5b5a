"""Cost of the learned stabilizer: its tick (median, p99, parts) and training per 10⁶ transitions.

Run: python benchmarks/gss_bench.py [--model M.npz] [--selection S] [--data DIR] [--scale 1e6]
     python benchmarks/gss_bench.py --against OTHER_CHECKOUT [--pairs 3] [--reps 3]
Prints figures; asserts nothing. The tick is timed inside a real in-process episode; training is
timed on the recordings under --data, optionally tiled to --scale transitions (tiling repeats
episodes, so it measures cost, not learning).

`--against` times the stabilizer of this checkout and of another (its root; say a `git archive`
of the commit before a change) in child processes, alternately, `--pairs` times. Each child runs
the same episode `--reps` times and keeps every tick's fastest run: the same tick does the same
work each time, so the per-tick minimum strips the host's slow spells that a median over one run
keeps, and the two sides are compared on what the code costs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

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

    def wrap(fn, key):
        def timed(*a, **k):
            t = time.perf_counter()
            out = fn(*a, **k)
            parts[key].append(time.perf_counter() - t)
            if key == "keep":
                parts["kept"].append(out is not None)
            return out

        return timed

    def none(self, *a):
        return None

    g = st.GlobalStabilizer
    # (part, key, replacement): the short cuts of the two one-level modes ("controllers",
    # "options") are switched off without `short_cut`
    parts_timed = [
        (GssModel, "action_values", "values", None),
        (GssModel, "level_values", "values", None),
        (GssModel, "controller_values", "values", None),
        (GssModel, "controller_value", "values", None),
        (g, "_scores", "scores", None),  # Eq. 16
        (g, "_best_controller", "selection", None),  # the rules on top (margin, dwell, floor)
        (g, "command", "tick", None),
        (g, "_keep_current", "keep", None if short_cut else none),
        (g, "_kept_option", "keep", None if short_cut else none),
        (Estimator, "update", "estimator", None),
    ]
    # (a checkout timed with `--against` may lack some of these parts)
    present = [p for p in parts_timed if hasattr(p[0], p[1])]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _, _ in present]
    for (obj, name, key, repl), (_, _, orig) in zip(present, saved, strict=True):
        setattr(obj, name, wrap(repl or orig, key))
    try:
        run_episode(spec)
    finally:
        for obj, name, fn in saved:
            setattr(obj, name, fn)
    parts.pop("keep", None)
    return parts


def _controller_name(model_path: str | None, selection: str | None) -> str:
    """The stabilizer's name; without a selection, the model runs as its defaults say."""
    name = f"gss:{model_path}" if model_path else "gss"
    return name if selection is None else f"{name}?selection={selection}"


def bench_tick(
    model_path: str | None, duration: float, selection: str | None, preset: str, motion: str
) -> None:
    """The stabilizer's tick with the short cut (only the kept controller's values) and
    without it (every value function each tick), the same episode, side by side."""
    model = GssModel.load(model_path)
    name = _controller_name(model_path, selection)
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


def best_of_runs(spec: EpisodeSpec, reps: int) -> dict[str, float]:
    """Medians (ms) of the per-tick fastest of `reps` runs of one episode: estimator, command
    and their sum (and the sum's p99)."""
    est, cmd = [], []
    for _ in range(reps):
        parts = _timed_episode(spec, True)
        n = len(parts["tick"])
        est.append(np.asarray(parts["estimator"][:n]))
        cmd.append(np.asarray(parts["tick"]))
    e, c = np.min(est, axis=0) * 1e3, np.min(cmd, axis=0) * 1e3
    return {
        "estimator": float(np.median(e)),
        "command": float(np.median(c)),
        "sum": float(np.median(e + c)),
        "sum p99": float(np.percentile(e + c, 99)),
    }


def bench_against(other: str, args: argparse.Namespace) -> None:
    """This checkout's stabilizer against another's, alternately, in child processes."""
    roots = {"against": Path(other).resolve(), "this checkout": Path(__file__).resolve().parents[1]}
    child = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        "--reps",
        str(args.reps),
        "--duration",
        str(args.duration),
        "--preset",
        args.preset,
        "--motion",
        args.motion,
    ]
    child += ["--selection", args.selection] if args.selection else []
    child += ["--model", args.model] if args.model else []
    runs: dict[str, list[dict]] = {k: [] for k in roots}
    for i in range(args.pairs):
        for label, root in roots.items():
            env = dict(os.environ, PYTHONPATH=str(root))
            out = subprocess.run(child, env=env, cwd=root, capture_output=True, text=True)
            if out.returncode != 0:
                raise SystemExit(f"{label} ({root}) failed: {out.stderr.strip().splitlines()[-1]}")
            runs[label].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"  pair {i + 1} {label:14s} " + _fmt(runs[label][-1]), flush=True)
    print(f"{args.motion} on {args.preset}, {args.duration:g} s, per-tick best of {args.reps} runs")
    for key in ("estimator", "command", "sum", "sum p99"):
        a = [r[key] for r in runs["against"]]
        b = [r[key] for r in runs["this checkout"]]
        ratios = ", ".join(f"{y / x:.2f}" for x, y in zip(a, b, strict=True))
        print(
            f"  {key:10s} against {min(a):.3f}–{max(a):.3f} ms, this {min(b):.3f}–{max(b):.3f} ms;"
            f" ratio per pair {ratios}"
        )


def _fmt(r: dict[str, float]) -> str:
    return "  ".join(f"{k} {v:.3f}" for k, v in r.items())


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
    ap.add_argument(
        "--selection", default=None, choices=st.SELECTIONS, help="default: the model's own"
    )
    ap.add_argument("--preset", default="table9-row1")
    ap.add_argument("--motion", default="double")
    ap.add_argument("--data", default=None, help="recordings to time training on")
    ap.add_argument("--scale", type=float, default=0.0, help="tile the data to this many rows")
    ap.add_argument("--against", default=None, help="another checkout's root to compare with")
    ap.add_argument("--pairs", type=int, default=3, help="--against: alternations")
    ap.add_argument("--reps", type=int, default=3, help="--against: runs per tick minimum")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:  # one side of --against: this process's checkout, figures as JSON
        name = _controller_name(args.model, args.selection)
        spec = EpisodeSpec(args.preset, 1001, args.duration, controller=name, motion=args.motion)
        print(json.dumps(best_of_runs(spec, args.reps)))
        return
    if args.against:
        bench_against(args.against, args)
        return
    bench_tick(args.model, args.duration, args.selection, args.preset, args.motion)
    if args.data:
        bench_training(args.data, args.scale)


if __name__ == "__main__":
    main()
