"""`gss check-ranking [MODEL]`: the values' ranking of controllers against rollouts."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from gss.control.controllers import MOTIONS
from gss.episode import EpisodeSpec
from gss.learning.ranking_check import (
    RankingJob,
    RankingReport,
    check_episode,
    checkpoints_from_rows,
)
from gss.runner import Task, run_tasks
from platform_sim.presets import get_preset


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check-ranking",
        help="branch episodes: each controller's rollout return against its learned score",
    )
    p.add_argument(
        "model", type=Path, nargs="?", default=None, help="model file (default: the embedded one)"
    )
    p.add_argument(
        "--trunk",
        default=None,
        help="controller that drives the episode between checkpoints (default: gss on MODEL)",
    )
    p.add_argument("--motion", default="double", choices=MOTIONS)
    p.add_argument("--preset", default="sim-tilt")
    p.add_argument("--impact", action="store_true", help="platform impacts")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=5000, help="first seed (keep clear of training)")
    p.add_argument("--duration", type=float, default=10.0, help="trunk episode length, s")
    p.add_argument("--every", type=float, default=1.0, help="s between checkpoints")
    p.add_argument("--start", type=float, default=0.5, help="s of the first checkpoint")
    p.add_argument(
        "--window", type=float, default=None, help="rollout s (default: until γⁿ ≤ 0.01)"
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--out", type=Path, default=Path("recordings/check-ranking"))
    p.set_defaults(func=_run)


def _run_job(job: RankingJob) -> dict:
    checkpoints, trunk = check_episode(job)
    return {"rows": RankingReport(checkpoints).rows(), "trunk_success": trunk.success}


def _run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    if not (args.duration > 0 and args.every > 0 and args.start > 0):
        raise ValueError("--duration, --every and --start must be positive")
    if args.window is not None and args.window <= 0:
        raise ValueError("--window must be positive")
    get_preset(args.preset)
    model = str(args.model) if args.model is not None else None
    if model is not None and not Path(model).exists():
        raise FileNotFoundError(f"no model file {model}")
    trunk = args.trunk or (f"gss:{model}" if model else "gss")
    impact = "platform" if args.impact else None
    jobs = []
    for i in range(args.episodes):
        spec = EpisodeSpec(
            args.preset, args.seed + i, args.duration, impact, True, True, trunk, args.motion
        )
        spec.validate()
        jobs.append(RankingJob(spec, model, args.every, args.start, args.window))
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    tasks = [Task(f"{trunk}|{j.spec.seed}", j) for j in jobs]
    rows: list[dict] = []
    for rec in run_tasks(tasks, _run_job, args.workers, out / "episodes.jsonl", "check-ranking"):
        if not rec["ok"]:
            raise RuntimeError(f"episode {rec['key']} failed: {rec['error']}")
        rows.extend(rec["result"]["rows"])
    report = RankingReport(checkpoints_from_rows(rows))
    if rows:
        with (out / "ranking.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        report.plot(out / "ranking.png")
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    settings.pop("func", None)
    (out / "summary.json").write_text(
        json.dumps({"settings": {**settings, "trunk": trunk}, **report.summary()}, indent=2)
    )
    print(report.text())
    print(f"\nwrote {out / 'ranking.csv'}, {out / 'ranking.png'} and {out / 'summary.json'}")
    return 0
