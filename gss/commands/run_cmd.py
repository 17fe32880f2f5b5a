"""`gss run`: one seeded episode in one process (plant, platform, controller; no bus)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tqdm import tqdm

from gss.commands.options import add_command_delay, output_folder
from gss.episode.factory import check_controller_ready
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.recording.layout import episode_file, refuse_overwrite


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run one seeded episode in one process and write its result")
    p.add_argument("--controller", default="fixed", help="TC1 … FB3, track1..3 or fixed")
    p.add_argument("--motion", default="double", help="double, single or stepping")
    p.add_argument("--preset", default="table9-row1", help="platform preset (gss platform --list)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds")
    p.add_argument("--impact", choices=["platform", "push"], default=None)
    p.add_argument("--no-noise", action="store_true", help="switch sensor noise off")
    add_command_delay(p)
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default recordings/run-…)"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the episode's recording if the output folder already has one",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    spec = EpisodeSpec(
        args.preset,
        args.seed,
        args.duration,
        args.impact,
        not args.no_noise,
        controller=args.controller,
        motion=args.motion,
        command_delay=args.command_delay,
    )
    spec.validate()
    check_controller_ready(spec.controller)  # a bad model file or option: before the bar
    out = args.out or Path("recordings") / time.strftime("run-%Y%m%d-%H%M%S")
    refuse_overwrite(episode_file(out, spec.seed), args.overwrite)  # before the episode, not after
    output_folder(out)
    with tqdm(total=spec.ticks, unit="tick", desc="episode", leave=False) as bar:
        result = run_episode(spec, on_tick=lambda k, n: bar.update(1))
    path = result.save(out, overwrite=args.overwrite)
    s = result.summary()
    verdict = (
        "stood" if s["success"] else f"FELL at {s['failure_time']:.3f} s ({s['failure_reason']})"
    )
    print(
        f"episode  controller={s['controller']} motion={s['motion']} preset={s['preset']} "
        f"seed={s['seed']} impact={s['impact'] or 'none'}"
    )
    print(f"result   {verdict}")
    print(
        f"sim      {s['simulated_s']:.2f} s in {s['wall_s']:.2f} s wall "
        f"({s['simulated_s'] / max(s['wall_s'], 1e-9):.1f}x real time)"
    )
    print(f"platform max tilt {s['max_platform_tilt_deg']:.1f} deg, impacts {s['impacts']}")
    print(
        f"support  min ZMP margin {1000 * s['min_support_margin_m']:.1f} mm, "
        f"max flip {s['max_flip_deg']:.2f} deg"
    )
    print(f"wrote    {path}")
    return 0
