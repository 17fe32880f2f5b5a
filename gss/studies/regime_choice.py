"""Which controller a stabilizer runs in each platform regime (docs/design.md#known-answer).

On a preset that alternates regimes the right choice is known per regime (`regime`'s answer:
TC1 in the jolts, TE1 in the shaking), so a learner's choice can be checked tick by tick rather
than only by whether the episode stood. Each tick gets the regime whose platform axes moved last
(the `regime` controller's rule, from the published platform state) and the Table 5 controller
that ran (gss.learning.options.controller_labels).

Run: python -m gss.studies.regime_choice CONTROLLER [--seed 1000] [--episodes 3] [--duration 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from gss.catalog import FAMILIES
from gss.control.regime_switch import DEFAULT_ANSWER
from gss.episode.run import EpisodeResult
from gss.learning.options import controller_labels
from platform_sim.presets import get_preset


def tick_regimes(
    platform_vel: np.ndarray, answer: tuple[tuple[str, str], ...] = DEFAULT_ANSWER
) -> np.ndarray:
    """(n,) index into `answer` of the regime of each tick: the one whose axes moved last
    (−1 before any moved)."""
    axes = np.array([get_preset(p).amplitude > 0 for p, _ in answer])  # (R, 6)
    moving = (np.asarray(platform_vel)[:, None, :] != 0) & axes[None]  # (n, R, 6)
    now = np.where(moving.any(axis=2).any(axis=1), np.argmax(moving.any(axis=2), axis=1), -1)
    last = np.maximum.accumulate(np.where(now >= 0, np.arange(len(now)), -1))
    return np.where(last >= 0, now[np.maximum(last, 0)], -1)


def regime_choice(
    result: EpisodeResult, answer: tuple[tuple[str, str], ...] = DEFAULT_ANSWER
) -> list[dict]:
    """Per regime of `answer`: its ticks, the share run by its own controller's family, the
    share by each family, and the switches between controllers per second in that regime."""
    s = result.signals
    regime = tick_regimes(s["platform_vel"], answer)
    label = controller_labels(s["active"], s["level"])
    fam = np.where(label >= 0, label // 3, -1)
    switched = np.r_[False, (label[1:] != label[:-1]) & (label[1:] >= 0) & (label[:-1] >= 0)]
    dt = float(np.median(np.diff(s["t"]))) if len(s["t"]) > 1 else 0.0
    out = []
    for r, (preset, right) in enumerate(answer):
        at = regime == r
        n = int(at.sum())
        shares = {f: float(np.mean(fam[at] == i)) if n else 0.0 for i, f in enumerate(FAMILIES)}
        out.append(
            {
                "regime": preset,
                "answer": right,
                "ticks": n,
                "right_family": shares[right[:2]],
                "families": shares,
                "switches_per_s": float(switched[at].sum() / (n * dt)) if n and dt else 0.0,
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    from gss.episode.run import run_episode
    from gss.episode.spec import EpisodeSpec

    ap = argparse.ArgumentParser(prog="python -m gss.studies.regime_choice")
    ap.add_argument("controller")
    ap.add_argument("--preset", default="known-answer")
    ap.add_argument("--motion", default="single")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args(argv)
    if not get_preset(args.preset).regimes:
        ap.error(f"preset {args.preset!r} does not alternate regimes")
    base = EpisodeSpec(args.preset, args.seed, args.duration, motion=args.motion)
    for seed in range(args.seed, args.seed + args.episodes):
        spec = dataclasses.replace(base, seed=seed, controller=args.controller)
        res = run_episode(spec)
        end = "stood" if res.success else f"fell at {res.failure_time:.1f} s"
        print(f"seed {seed}: {end}")
        for row in regime_choice(res):
            top = sorted(row["families"].items(), key=lambda kv: -kv[1])[:3]
            shares = ", ".join(f"{f} {v:.0%}" for f, v in top if v > 0)
            print(
                f"  {row['regime']:9s} {row['ticks']:5d} ticks: {row['answer'][:2]} (the answer) "
                f"{row['right_family']:.0%} of them; {shares}; "
                f"{row['switches_per_s']:.1f} switches/s"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
