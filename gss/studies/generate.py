"""Training data: seeded episodes of the 18 model-based controllers, one recording each.

Per motion and impact setting, every Table 5 controller that applies runs `episodes` seeded
episodes, and `switching` more episodes switch between controllers and levels at random
(switched behaviour needs support: docs/design.md#training-data). Each recording's path names
what it is — `<out>/<preset>/<motion>/<impact>/<controller>/episode_<seed>.*` — so a second run
skips what exists (resumable) and shards generated elsewhere merge by copying, with no
renumbering. The JSON summary is written last and marks a finished episode.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from gss.catalog import CONTROLLER_NAMES, SWITCH, applies
from gss.control.switching import check_dither, check_pool, switch_candidates
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.studies.runner import Task, run_tasks


@dataclass(frozen=True)
class Job:
    spec: EpisodeSpec
    out_dir: Path

    @property
    def marker(self) -> Path:
        return self.out_dir / f"episode_{self.spec.seed:06d}.json"


def episode_dir(out: Path, spec: EpisodeSpec) -> Path:
    """'switch?dither=0.1' is filed as 'switch-dither0.1' (no query characters in paths)."""
    name = spec.controller.replace("?", "-").replace("=", "").replace("&", "-")
    return out / spec.preset / spec.motion / (spec.impact or "none") / name


def plan(
    out: Path,
    motions: list[str],
    impacts: list[str | None],
    preset: str,
    episodes: int,
    switching: int,
    seed: int,
    duration: float,
    controllers: list[str] | None = None,
    dither: float = 0.0,
    pool: str | None = None,
) -> list[Job]:
    """Every episode of a generation run; seeds are shared across controllers of a cell.

    dither > 0: the switching episodes dither their action targets; pool ('TC+TE+TB'): they
    switch only among those families or controllers (gss.control.switching).
    """
    if episodes < 0 or switching < 0 or episodes + switching == 0:
        raise ValueError("need a positive number of episodes")
    options = []
    if pool is not None:
        options.append(f"pool={pool}")
        if switching:  # fail before any episode runs if a motion has none of the pool
            for motion in motions:
                switch_candidates(motion, check_pool(pool))
    if dither != 0:
        options.append(f"dither={check_dither(dither):g}")
    switch = f"{SWITCH}?{'&'.join(options)}" if options else SWITCH
    jobs = []
    for motion in motions:
        for impact in impacts:
            names = [c for c in (controllers or CONTROLLER_NAMES) if applies(c, motion)]
            runs = [(c, seed + i) for c in names for i in range(episodes)]
            runs += [(switch, seed + i) for i in range(switching)]
            for ctrl, s in runs:
                spec = EpisodeSpec(preset, s, duration, impact, True, True, ctrl, motion)
                spec.validate()
                jobs.append(Job(spec, episode_dir(out, spec)))
    return jobs


def _run_job(job: Job) -> dict:
    result = run_episode(job.spec)
    # Only unfinished episodes run (no summary yet), so a file here is this episode's own
    # interrupted attempt: replacing it is the resume.
    result.save(job.out_dir, overwrite=True)  # the recording, then the summary (finished marker)
    return result.summary()


def generate(
    jobs: list[Job], workers: int | None = None, address: str | None = None
) -> Iterator[dict]:
    """Run the jobs not yet finished on a local pool; yields each new episode's summary.

    An episode that raises twice is yielded as {"error": …, "spec": …} (and has no marker, so
    the next run tries it again).
    """
    todo = [j for j in jobs if not j.marker.exists()]
    tasks = [Task(str(j.marker), j) for j in todo]
    for rec in run_tasks(tasks, _run_job, workers, None, "generate", address=address):
        if rec["ok"]:
            yield rec["result"]
        else:
            job = next(j for j in todo if str(j.marker) == rec["key"])
            yield {"error": rec["error"], "spec": asdict(job.spec)}
