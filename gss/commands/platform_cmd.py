"""`gss platform`: generate a seeded platform trajectory into an .npz file, or list presets."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gss.commands.options import output_file
from platform_sim import PRESETS, ImpactConfig, PlatformTrajectory, generate_motion, get_preset
from robot_io.frames import AXIS_NAMES

EXIT_USAGE = 2


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the `platform` subcommand."""
    p = subparsers.add_parser(
        "platform",
        help="generate a random platform trajectory (.npz) or list the presets",
        description="Generate a seeded random amplitude-limited platform trajectory. The npz "
        "holds t, pose, vel, acc (N x 6; m, rad, SI), impact (N, 0/1) and push (N x 3, N).",
    )
    p.add_argument("--list", action="store_true", help="print the preset names and exit")
    p.add_argument("--preset", help="motion preset (see --list)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--duration", type=float, help="length of the trajectory, s")
    p.add_argument("--dt", type=float, default=0.001, help="sample period, s (default 0.001)")
    p.add_argument("--out", type=Path, help="output file (.npz)")
    p.add_argument("--impact", choices=("platform", "push"), help="add impacts of this kind")
    p.add_argument(
        "--rate-step",
        type=float,
        default=None,
        help="platform impact: angular velocity pulse, deg/s (default: calibrated, "
        "0.47 x weight contact-force spike)",
    )
    p.add_argument(
        "--push-force",
        type=float,
        default=None,
        help="push impact: force on the torso, N (default 0.47 x robot weight)",
    )
    p.set_defaults(func=run)
    return p


def _fail(message: str) -> int:
    print(f"gss platform: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _impact_config(args: argparse.Namespace) -> ImpactConfig | None:
    if args.impact is None:
        return None
    extra = {} if args.push_force is None else {"push_force": args.push_force}
    if args.rate_step is not None:
        extra["rate_step"] = float(np.deg2rad(args.rate_step))
    return ImpactConfig(kind=args.impact, **extra)


def _summary(traj: PlatformTrajectory, limits: np.ndarray, impacts: ImpactConfig | None) -> str:
    lines = [f"samples: {len(traj)} ({traj.t[-1]:.3f} s at dt {traj.dt:g} s)"]
    peak = np.abs(traj.pose).max(axis=0)
    for i, name in enumerate(AXIS_NAMES):
        if i < 3:
            lines.append(
                f"  {name:5s} max |disp.| {peak[i] * 1e3:7.2f} mm   limit {limits[i] * 1e3:7.2f}"
            )
        else:
            lines.append(
                f"  {name:5s} max |angle| {np.rad2deg(peak[i]):7.2f} deg  "
                f"limit {np.rad2deg(limits[i]):7.2f}"
            )
    note = ""
    if impacts is not None and impacts.kind == "platform":
        extra = np.rad2deg(impacts.rate_step * (impacts.ramp + impacts.hold))
        note = f" (platform pulses may add up to {extra:.2f} deg to roll/pitch)"
    lines.append(f"impacts: {traj.impact_times.size}{note}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Entry point of `gss platform`; returns the exit code."""
    if args.list:
        print("\n".join(PRESETS))
        return 0
    missing = [f"--{k}" for k in ("preset", "duration", "out") if getattr(args, k) is None]
    if missing:
        return _fail(f"missing {', '.join(missing)} (or use --list)")
    try:
        output_file(args.out)
        preset = get_preset(args.preset)
        impacts = _impact_config(args)
        if not args.duration > 0:
            raise ValueError(f"--duration must be > 0 s, got {args.duration}")
        traj = generate_motion(
            preset, np.random.default_rng(args.seed), args.duration, args.dt, impacts
        )
    except ValueError as exc:
        return _fail(str(exc))
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as fh:  # a file handle keeps numpy from appending ".npz"
        np.savez(
            fh,
            t=traj.t,
            pose=traj.pose,
            vel=traj.vel,
            acc=traj.acc,
            impact=traj.impact,
            push=traj.push,
            impact_times=traj.impact_times,
            preset=preset.name,
            seed=args.seed,
            dt=traj.dt,
            impact_kind="" if impacts is None else impacts.kind,
        )
    print(f"wrote {out}  preset {preset.name}  seed {args.seed}")
    print(_summary(traj, preset.amplitude, impacts))
    return 0
