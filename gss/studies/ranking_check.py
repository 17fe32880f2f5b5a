"""The values' ranking of controllers against rollouts from one state (docs/design.md#evaluation).

The run-time stabilizer picks the Table 5 controller with the largest score (Eq. 16). Whether
that is the right pick can be measured directly in simulation: at checkpoints along an episode
the plant is saved, each applicable controller takes over the commanded state and runs for a
rollout window, and its discounted return (Eq. 19, the same γ and failure reward the values
were trained with) is compared with its score. The trunk episode then continues exactly as if
nothing had happened (the plant is restored; tested bit for bit). What the checkpoints say is
measured in `gss.studies.ranking_report`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gss.control.controllers import BalanceController, CommandedState, usable_families
from gss.control.reward import reward
from gss.episode.run import EpisodeResult, run_episode
from gss.episode.spec import EpisodeSpec, platform_trajectory
from gss.learning.model import GssModel
from gss.learning.stabilizer import GlobalStabilizer
from gss.learning.train import weighted_reward
from gss.studies.ranking_report import Checkpoint
from gss.timeline import CommandPipe
from robot_io.pybullet_plant import PlantConfig, PybulletPlant

TAIL = 0.01  # the default window: until γ^n has fallen to this (99% of the discount mass)


def window_ticks(gamma: float, tail: float = TAIL) -> int:
    """Ticks until γ^n ≤ tail: the part of the future the values weigh."""
    if not 0 < gamma < 1 or not 0 < tail < 1:
        raise ValueError(f"need 0 < γ < 1 and 0 < tail < 1, got {gamma}, {tail}")
    return int(math.ceil(math.log(tail) / math.log(gamma)))


def discounted_return(rewards: np.ndarray, gamma: float) -> float:
    """Σ_i γ^i r_{i}: the rollout's return from the first reward after the checkpoint."""
    r = np.asarray(rewards, dtype=float)
    return float(r @ gamma ** np.arange(len(r)))


@dataclass(frozen=True)
class RankingJob:
    """One trunk episode and its checkpoints (a picklable task for the runner)."""

    spec: EpisodeSpec
    model: str | None  # model file of the scores (None: the embedded model)
    every: float = 1.0  # s between checkpoints
    start: float = 0.5  # s of the first checkpoint
    window: float | None = None  # rollout length in s (None: until γ^n ≤ TAIL)
    # only the last `before_fall` s before the trunk falls, every `every` s back from the fall
    # (the trunk is run once first to find it; a trunk that stands gives no checkpoints)
    before_fall: float | None = None
    candidates: tuple[str, ...] | None = None  # roll out only these (None: every one that applies)


def score_candidates(
    scorer: GlobalStabilizer, trunk: BalanceController, k: int
) -> tuple[list[str], np.ndarray]:
    """The applicable Table 5 controllers at tick k and their scores, from the trunk's x and B
    (read right after its tick-k command)."""
    families = usable_families(trunk.motion.target(k))
    v, _ = scorer.learned.action_values(trunk.last_x)
    table = scorer.controller_scores(v, trunk.state.B, families)  # (families, levels)
    names = [f"{f}{lv}" for f in families for lv in range(1, table.shape[1] + 1)]
    return names, table.ravel().copy()


def rescore(
    checkpoints: Sequence[Checkpoint], spec: EpisodeSpec, model: str | None
) -> list[Checkpoint]:
    """The same checkpoints scored by another model: the trunk is rerun (it is deterministic)
    and x and B read at each checkpoint; the rollouts, the expensive part, are reused.

    `spec` is the trunk episode (its seed is each checkpoint's); the returns were discounted
    with the first model's γ, so the new one must have the same horizon.
    """
    scorer = GlobalStabilizer(model)
    out: list[Checkpoint] = []
    for seed in sorted({c.seed for c in checkpoints}):
        mine = {c.tick: c for c in checkpoints if c.seed == seed}
        new = _scores_along(dataclasses.replace(spec, seed=seed), scorer, set(mine))
        for k, c in sorted(mine.items()):
            scored = dict(zip(*new[k], strict=True)) if k in new else {}
            if not set(c.candidates) <= set(scored):
                raise ValueError(
                    f"seed {seed} tick {k}: the rerun trunk does not reach this checkpoint "
                    "as recorded (another trunk, preset or code?)"
                )
            scores = np.array([scored[name] for name in c.candidates])
            out.append(dataclasses.replace(c, scores=scores))
    return out


def _scores_along(spec: EpisodeSpec, scorer: GlobalStabilizer, ticks: set[int]) -> dict:
    """{tick: (names, scores)} at the given ticks of one trunk episode."""
    found: dict[int, tuple[list[str], np.ndarray]] = {}

    def on_control(k: int, trunk) -> None:
        if k in ticks:
            found[k] = score_candidates(scorer, trunk, k)

    run_episode(spec, on_control=on_control)
    return found


def check_episode(
    job: RankingJob, plant: PybulletPlant | None = None
) -> tuple[list[Checkpoint], EpisodeResult]:
    """Run the trunk episode and branch every candidate controller at each checkpoint.

    Returns the checkpoints and the trunk episode (the same as without branching)."""
    spec = job.spec
    own = plant is None
    plant = plant or PybulletPlant(PlantConfig(sensor_noise=spec.sensor_noise))
    try:
        scorer = GlobalStabilizer(job.model, plant.kin, dt=plant.config.control_dt)
        learned: GssModel = scorer.learned
        gamma = float(learned.meta.get("gamma", 0.99))
        weight = float(learned.meta.get("config", {}).get("tracking_weight", 1.0))
        dt = plant.config.control_dt
        n_win = window_ticks(gamma) if job.window is None else max(1, round(job.window / dt))
        traj = platform_trajectory(spec, dt)  # the one the trunk episode runs on
        n = len(traj.t) - 1
        first, step = max(1, round(job.start / dt)), max(1, round(job.every / dt))
        if job.before_fall is None:
            marks = set(range(first, n - n_win + 1, step))
        else:
            plain = run_episode(spec, plant=plant)
            if plain.success:
                return [], plain
            fall, back = plain.ticks, round(job.before_fall / dt)
            marks = {k for k in range(fall - step, fall - back - 1, -step) if first <= k}
            marks = {k for k in marks if k + n_win <= n}
        span = plant.params.upper - plant.params.lower
        saved: dict[int, CommandedState] = {}  # by the checkpoint tick it is for
        found: list[Checkpoint] = []

        def rollout(name: str, state: CommandedState, targets, k: int) -> tuple[float, float]:
            """(discounted return, fall time after k or NaN) of `name` taking over at tick k."""
            ctrl = BalanceController(name, plant.kin, targets, dt)
            ctrl.take_over(state)
            rewards = np.zeros(n_win)
            # The trunk's command of tick k-1 (its commanded state) still acts first when
            # commands act a tick late, in the stance the plant already has.
            pipe = CommandPipe(spec.command_delay, (state.theta, state.dtheta, plant.stance))
            for i, j in enumerate(range(k, k + n_win)):
                stance = ctrl.stance  # rollouts run the plan's timer (no estimator in them)
                cmd, vel = ctrl.command(traj.pose[j], traj.vel[j], traj.acc[j])
                cmd, vel, stance = pipe.push((cmd, vel, stance))
                if set(stance) != set(plant.stance):
                    plant.set_stance(stance)
                reading = plant.step(
                    cmd, vel, traj.pose[j + 1], traj.vel[j + 1], traj.acc[j + 1], traj.push[j]
                )
                failed = plant.truth.failed
                theta_d = targets.target(ctrl.tick).theta
                rewards[i] = reward(theta_d, reading.joint_pos, span, failed)
                if failed:
                    break
            got = rewards[: i + 1]
            terminal = np.zeros(len(got), dtype=bool)
            terminal[-1] = failed
            g = discounted_return(weighted_reward(got, terminal, weight), gamma)
            return g, (i + 1) * dt if failed else float("nan")

        def on_control(k: int, trunk) -> None:
            if k + 1 in marks:  # the trunk's state before its command at the checkpoint
                saved[k + 1] = trunk.commanded_state()
            if k not in saved or plant.truth.failed:
                return
            state, targets = saved.pop(k), trunk.motion
            names, scores = score_candidates(scorer, trunk, k)
            if job.candidates is not None:
                keep = [i for i, name in enumerate(names) if name in job.candidates]
                names, scores = [names[i] for i in keep], scores[keep]
            snap = plant.save()
            try:
                results = []
                for name in names:
                    plant.restore(snap)
                    results.append(rollout(name, state, targets, k))
            finally:
                plant.restore(snap)
                plant.discard(snap)
            current = getattr(trunk, "current", None)
            found.append(
                Checkpoint(
                    spec.seed,
                    k,
                    names,
                    scores,
                    np.array([r for r, _ in results]),
                    np.array([not np.isnan(t) for _, t in results]),
                    np.array([t for _, t in results]),
                    f"{current[0]}{current[1]}" if current else None,
                    np.array(trunk.last_x, dtype=float),
                )
            )

        trunk = run_episode(spec, plant=plant, on_control=on_control)
        return found, trunk
    finally:
        if own:
            plant.close()
