"""`gss check-ranking [MODEL]`: the values' ranking of controllers against rollouts."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from gss.catalog import CONTROLLER_NAMES, MOTIONS, applies
from gss.commands.options import output_folder
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel
from gss.studies.evaluate import expand
from gss.studies.ranking_check import RankingJob, check_episode, rescore
from gss.studies.ranking_report import RankingReport, checkpoints_from_rows
from gss.studies.runner import Task, other_settings_note, run_tasks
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
    p.add_argument(
        "--before-fall",
        type=float,
        default=None,
        metavar="S",
        help="only the last S s before the trunk falls, every --every s back from the fall",
    )
    p.add_argument(
        "--candidates",
        default=None,
        help="roll out only these controllers (a list; default: every one that applies)",
    )
    p.add_argument(
        "--rescore",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="score a finished run's checkpoints with MODEL instead, reusing its rollouts",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("recordings/check-ranking"),
        help="results folder; the same command run again resumes from its journal (episodes.jsonl)",
    )
    p.set_defaults(func=_run)


def _run_job(job: RankingJob) -> dict:
    checkpoints, trunk = check_episode(job)
    return {
        "rows": RankingReport(checkpoints).rows(),
        "states": [[c.seed, c.tick, c.x.tolist()] for c in checkpoints if c.x is not None],
        "trunk_success": trunk.success,
    }


def _run(args: argparse.Namespace) -> int:
    model = str(args.model) if args.model is not None else None
    if model is not None and not Path(model).exists():
        raise FileNotFoundError(f"no model file {model}")
    if args.rescore is not None:
        return _rescore(args, model)
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    if not (args.duration > 0 and args.every > 0 and args.start > 0):
        raise ValueError("--duration, --every and --start must be positive")
    if args.window is not None and args.window <= 0:
        raise ValueError("--window must be positive")
    if args.before_fall is not None and args.before_fall <= 0:
        raise ValueError("--before-fall must be positive")
    get_preset(args.preset)
    candidates = None
    if args.candidates is not None:
        candidates = tuple(expand(args.candidates, CONTROLLER_NAMES, "controller"))
        for name in candidates:
            if not applies(name, args.motion):
                raise ValueError(f"{name} does not apply to {args.motion} stance")
    trunk = args.trunk or (f"gss:{model}" if model else "gss")
    impact = "platform" if args.impact else None
    jobs = []
    for i in range(args.episodes):
        spec = EpisodeSpec(
            args.preset, args.seed + i, args.duration, impact, True, True, trunk, args.motion
        )
        spec.validate()
        jobs.append(
            RankingJob(
                spec, model, args.every, args.start, args.window, args.before_fall, candidates
            )
        )
    out: Path = args.out
    output_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    # the key names everything a result depends on, so a changed command never resumes stale work
    setting = f"{trunk}|{model}|{args.preset}|{args.motion}|{impact}|{args.duration}|"
    setting += f"{args.every}|{args.start}|{args.window}|{args.before_fall}|{candidates}"
    tasks = [Task(f"{setting}|{j.spec.seed}", j) for j in jobs]
    rows: list[dict] = []
    states: list = []
    failed = []
    for rec in run_tasks(tasks, _run_job, args.workers, out / "episodes.jsonl", "check-ranking"):
        if rec["ok"]:
            rows.extend(rec["result"]["rows"])
            states.extend(rec["result"].get("states", []))
        else:  # raised twice: named, and the other episodes still count
            failed.append(f"seed {rec['key'].rsplit('|', 1)[1]}: {rec['error']}")
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    settings.pop("func", None)
    settings["trunk"] = trunk
    _write(out, rows, {"settings": settings, "gamma": _gamma(model)})
    if states:  # x at each checkpoint, for studies of what the state says about the choice
        np.savez(
            out / "states.npz",
            seed=np.array([s[0] for s in states]),
            tick=np.array([s[1] for s in states]),
            x=np.array([s[2] for s in states]),
        )
    note = other_settings_note(out / "episodes.jsonl", tasks)
    if note:
        print(note)
    for line in failed:
        print(f"failed: {line}")
    return 1 if failed else 0


def _rescore(args: argparse.Namespace, model: str | None) -> int:
    """Score a finished run's checkpoints with another model, reusing its rollouts."""
    run: Path = args.rescore
    try:
        before = json.loads((run / "summary.json").read_text())
        with (run / "ranking.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        settings = before["settings"]
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{run} is not a finished check-ranking run: {exc}") from None
    gamma = _gamma(model)
    if abs(gamma - float(before["gamma"])) > 1e-12:
        raise ValueError(
            f"the rollouts in {run} were discounted with γ = {before['gamma']:.6f}, this model "
            f"has γ = {gamma:.6f}: rescoring needs a model of the same horizon"
        )
    impact = "platform" if settings["impact"] else None
    spec = EpisodeSpec(
        settings["preset"],
        0,
        settings["duration"],
        impact,
        True,
        True,
        settings["trunk"],
        settings["motion"],
    )
    checkpoints = rescore(checkpoints_from_rows(rows), spec, model)
    out: Path = args.out
    output_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"settings": {**settings, "rescored_from": str(run), "model": model}, "gamma": gamma}
    _write(out, RankingReport(checkpoints).rows(), meta)
    return 0


def _gamma(model: str | None) -> float:
    return float(GssModel.load(model).meta.get("gamma", 0.99))


def _write(out: Path, rows: list[dict], meta: dict) -> None:
    """ranking.csv, ranking.png, summary.json, and the report on stdout."""
    report = RankingReport(checkpoints_from_rows(rows))
    out.mkdir(parents=True, exist_ok=True)
    if rows:
        with (out / "ranking.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        report.plot(out / "ranking.png")
    (out / "summary.json").write_text(json.dumps({**meta, **report.summary()}, indent=2))
    print(report.text())
    print(f"\nwrote {out / 'ranking.csv'}, {out / 'ranking.png'} and {out / 'summary.json'}")
