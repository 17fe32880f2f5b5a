"""Recording cost: episode wall time with and without the `.rrd` recorder, file size per
episode, and dataset build speed (transitions/s) from many recordings (docs/recordings.md).

Run: python benchmarks/recording_bench.py [--duration 20] [--recordings 100] [--short 2.0]
Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import gss.nodes.recorder_node as rn
from gss.cosim.launch import launch
from gss.data.dataset import build_dataset
from gss.data.npz_episode import NpzEpisodeWriter
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.recording.rrd_reader import read_episode
from gss.recording.rrd_writer import write_signals
from gss.run_config import RunConfig


class NullWriter:
    """Takes the recorder's rows and keeps nothing: the episode without recording."""

    def write(self, key, tick, sim_time, values) -> None:  # noqa: ANN001
        pass

    def flush(self, summary=None) -> None:  # noqa: ANN001
        pass

    def close(self, summary) -> None:  # noqa: ANN001
        pass


def cosim(out: Path, name: str, duration: float, writer, repeat: int) -> tuple[float, Path]:  # noqa: ANN001
    """Best wall time of ``repeat`` in-process launches with ``writer`` (None: the .rrd one)."""
    saved = rn.default_writer
    if writer is not None:
        rn.default_writer = writer
    best = float("inf")
    try:
        for i in range(repeat):
            cfg = RunConfig().with_values(
                run__bus="inprocess",
                run__out=str(out / f"{name}{i}"),
                episode__duration=duration,
                episode__controller="TB2",
            )
            t0 = time.perf_counter()
            result = launch(cfg)
            best = min(best, time.perf_counter() - t0)
        return best, result.recording
    finally:
        rn.default_writer = saved


def mb(path: Path) -> float:
    return os.path.getsize(path) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per episode")
    ap.add_argument("--repeat", type=int, default=2, help="launches per writer (best is shown)")
    ap.add_argument("--recordings", type=int, default=100, help="recordings for the dataset")
    ap.add_argument("--short", type=float, default=2.0, help="simulated s of each of those")
    ap.add_argument(
        "--distinct",
        type=int,
        default=5,
        help="distinct episodes simulated for them (written round-robin)",
    )
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="recording-bench-") as tmp:
        out = Path(tmp)
        print(f"== co-simulation, in-process, TB2, {args.duration:g} s simulated")
        bare, _ = cosim(out, "null", args.duration, lambda path, cfg: NullWriter(), args.repeat)
        npz, npz_path = cosim(
            out,
            "npz",
            args.duration,
            lambda path, cfg: NpzEpisodeWriter(path.with_suffix(".npz")),
            args.repeat,
        )
        rrd, rrd_path = cosim(out, "rrd", args.duration, None, args.repeat)
        print(f"no recording   {bare:6.2f} s wall")
        print(
            f"npz recorder   {npz:6.2f} s wall  ({npz / bare:.2f}x)  "
            f"{mb(npz_path.with_suffix('.npz')):.1f} MB"
        )
        print(
            f"rrd recorder   {rrd:6.2f} s wall  ({rrd / bare:.2f}x)  {mb(rrd_path):.1f} MB "
            "(messages, 3D scene, views, blueprint)"
        )

        print(f"(best of {args.repeat}; the recorder's writer thread shares the CPU)")
        print(f"\n== one-process run_episode, TB2, {args.duration:g} s simulated")
        t0 = time.perf_counter()
        res = run_episode(EpisodeSpec(duration=args.duration, controller="TB2"))
        run_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        path = res.save(out / "save")
        save_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        read_episode(path)
        read_s = time.perf_counter() - t0
        print(f"run_episode    {run_s:6.2f} s wall")
        print(
            f"save (.rrd)    {save_s:6.2f} s  ({(run_s + save_s) / run_s:.2f}x with it)  "
            f"{mb(path):.1f} MB"
        )
        print(f"read_episode   {read_s:6.3f} s")

        n = args.recordings
        print(
            f"\n== dataset from {n} recordings of {args.short:g} s "
            f"({args.distinct} distinct episodes)"
        )
        sigs = [
            run_episode(EpisodeSpec(seed=s, duration=args.short, controller="TB2"))
            for s in range(args.distinct)
        ]
        src = out / "many"
        t0 = time.perf_counter()
        for i in range(n):
            r = sigs[i % len(sigs)]
            write_signals(src / f"episode_{i:06d}.rrd", r.signals, {**r.summary(), "seed": i})
        write_s = time.perf_counter() - t0
        size = sum(mb(p) for p in src.glob("*.rrd"))
        t0 = time.perf_counter()
        built = build_dataset([src], out / "ds", progress=False)
        build_s = time.perf_counter() - t0
        parquet = sum(mb(p) for p in (out / "ds").rglob("*.parquet"))
        print(f"write          {write_s:6.2f} s for {n} files ({size:.0f} MB)")
        print(
            f"build          {build_s:6.2f} s: {built.transitions} transitions, "
            f"{built.transitions / build_s:,.0f} transitions/s, {parquet:.0f} MB parquet"
        )


if __name__ == "__main__":
    main()
