"""The learned values' ranking of controllers against rollouts from the same state (DESIGN §20).

The run-time stabilizer picks the Table 5 controller with the largest score (Eq. 16). Whether
that is the right pick can be measured directly in simulation: at checkpoints along an episode
the plant is saved, each applicable controller takes over the commanded state and runs for a
rollout window, and its discounted return (Eq. 19, the same γ and failure reward the values
were trained with) is compared with its score. The trunk episode then continues exactly as if
nothing had happened (the plant is restored; tested bit for bit).

Per checkpoint: the scores' rank correlation with the returns, whether the top-scored
controller is the best, the return it gives up (regret), and in "critical" states (some
controllers fall within the window and some do not) whether the top-scored one survives. Over
all (checkpoint, controller) pairs: how well the scores separate falls from survivals (AUC).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from gss.control.controllers import BalanceController, CommandedState, usable_families
from gss.episode import EpisodeResult, EpisodeSpec, episode_rngs, reward, run_episode
from gss.learning.model import GssModel
from gss.learning.stabilizer import GlobalStabilizer
from gss.learning.train import weighted_reward
from platform_sim.impacts import ImpactConfig
from platform_sim.motion import generate_motion
from robot_io.pybullet_plant import PlantConfig, PybulletPlant

FAILURE_REWARD = -100.0  # Eq. 19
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


@dataclass
class Checkpoint:
    """One branched state: each candidate controller's score, rollout return and fall."""

    seed: int
    tick: int
    candidates: list[str]
    scores: np.ndarray  # (c,) Eq. 16 scores at x
    returns: np.ndarray  # (c,) discounted rollout returns
    fell: np.ndarray  # (c,) bool: fell within the window
    fall_time: np.ndarray  # (c,) s after the checkpoint (NaN: stood)
    current: str | None  # the trunk's controller at the checkpoint (learned trunks)
    x: np.ndarray | None = None  # the 113 system variables there (for studies; not in the CSV)

    @property
    def critical(self) -> bool:
        """Some candidates fall within the window and some do not: the choice matters."""
        return bool(self.fell.any() and not self.fell.all())

    def picked(self) -> int:
        """The top-scored candidate (the first on ties, as the stabilizer breaks them)."""
        return int(np.argmax(self.scores))

    def rank_correlation(self) -> float:
        """Spearman ρ of scores with returns (NaN when either is constant)."""
        if np.ptp(self.scores) == 0 or np.ptp(self.returns) == 0:
            return float("nan")
        return float(spearmanr(self.scores, self.returns).statistic)

    def regret(self) -> float:  # 0: the top-scored one is (one of) the best
        """Best rollout return minus the return of the top-scored candidate (≥ 0)."""
        return float(self.returns.max() - self.returns[self.picked()])


def separation_auc(scores: np.ndarray, fell: np.ndarray) -> float:
    """P(score of a survivor > score of a faller), ties ½: 1 separates perfectly, ½ is chance."""
    s, f = np.asarray(scores, float), np.asarray(fell, bool)
    up, down = s[~f], s[f]
    if not len(up) or not len(down):
        return float("nan")
    diff = up[:, None] - down[None, :]
    return float(((diff > 0) + 0.5 * (diff == 0)).mean())


@dataclass
class RankingReport:
    checkpoints: list[Checkpoint]

    def summary(self) -> dict:
        cps = self.checkpoints
        crit = [c for c in cps if c.critical]
        rho = np.array([c.rank_correlation() for c in cps])
        scores = np.concatenate([c.scores for c in cps]) if cps else np.zeros(0)
        fell = np.concatenate([c.fell for c in cps]) if cps else np.zeros(0, bool)
        cur = [c for c in crit if c.current in c.candidates]
        fixed = _stand_rates(crit)
        best_fixed = max(fixed, key=fixed.__getitem__) if fixed else None
        return {
            "checkpoints": len(cps),
            "critical": len(crit),
            "median_rank_correlation": _nanmedian(rho),
            "top1": _mean([c.regret() <= 1e-9 for c in cps]),
            "mean_regret": _mean([c.regret() for c in cps]),
            "fall_auc": separation_auc(scores, fell),
            # in critical states: does the top-scored controller stand, against a random pick?
            "critical_picked_stands": _mean([not c.fell[c.picked()] for c in crit]),
            "critical_random_stands": _mean([1.0 - c.fell.mean() for c in crit]),
            "critical_current_stands": _mean(
                [not c.fell[c.candidates.index(c.current)] for c in cur]
            ),
            # the fair comparison: the one controller that stands most often there
            "critical_best_fixed": best_fixed,
            "critical_best_fixed_stands": fixed[best_fixed] if best_fixed else float("nan"),
            "critical_stand_rates": fixed,
            # how much of the differences between controllers is state-independent
            "score_controller_r2": controller_r2(cps, "scores"),
            "return_controller_r2": controller_r2(cps, "returns"),
        }

    def text(self) -> str:
        s = self.summary()
        labels = (
            ("median_rank_correlation", "median rank correlation of scores with rollout returns"),
            ("top1", "top-scored controller is (one of) the best"),
            ("mean_regret", "mean regret (return given up by the top-scored one)"),
            ("fall_auc", "scores separate falls from survivals (AUC)"),
            ("critical_picked_stands", "critical states: the top-scored controller stands"),
            ("critical_random_stands", "critical states: a controller drawn at random stands"),
            ("critical_current_stands", "critical states: the trunk's own choice stands"),
            ("critical_best_fixed_stands", "critical states: the best single controller stands"),
            ("score_controller_r2", "scores: controller differences common to every state"),
            ("return_controller_r2", "returns: controller differences common to every state"),
        )
        lines = [
            f"{s['checkpoints']} checkpoints, {s['critical']} critical "
            "(some controllers fall within the window, some stand)"
        ]
        lines += [f"{text:55s} {s[key]:7.3f}" for key, text in labels]
        if s["critical_best_fixed"]:
            lines[-3] += f"  ({s['critical_best_fixed']})"
        return "\n".join(lines)

    def rows(self) -> list[dict]:
        """One row per (checkpoint, candidate), for the CSV."""
        out = []
        for c in self.checkpoints:
            for i, name in enumerate(c.candidates):
                out.append(
                    {
                        "seed": c.seed,
                        "tick": c.tick,
                        "controller": name,
                        "score": float(c.scores[i]),
                        "return": float(c.returns[i]),
                        "fell": bool(c.fell[i]),
                        "fall_time": "" if np.isnan(c.fall_time[i]) else float(c.fall_time[i]),
                        "picked": i == c.picked(),
                        "current": name == c.current,
                    }
                )
        return out

    def plot(self, path) -> None:
        """Scores against rollout returns (falls marked), and the per-checkpoint ρ."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
        for c in self.checkpoints:
            ax.scatter(c.returns[~c.fell], c.scores[~c.fell], s=8, c="tab:blue")
            ax.scatter(c.returns[c.fell], c.scores[c.fell], s=8, c="tab:red")
            p = c.picked()
            ax.scatter(c.returns[p], c.scores[p], s=30, facecolors="none", edgecolors="k")
        ax.set_xlabel("rollout return")
        ax.set_ylabel("score (Eq. 16)")
        ax.set_title("blue: stood, red: fell within the window; circled: top-scored")
        rho = np.array([c.rank_correlation() for c in self.checkpoints])
        bx.hist(rho[np.isfinite(rho)], bins=20, range=(-1, 1), color="tab:gray")
        bx.set_xlabel("Spearman ρ (scores vs returns) per checkpoint")
        bx.set_ylabel("checkpoints")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)


def _stand_rates(critical: Sequence[Checkpoint]) -> dict[str, float]:
    """Per controller, the fraction of the critical states it was tried in where it stood."""
    tried: dict[str, list[bool]] = {}
    for c in critical:
        for name, fell in zip(c.candidates, c.fell, strict=True):
            tried.setdefault(name, []).append(not fell)
    return {name: float(np.mean(v)) for name, v in tried.items()}


def controller_r2(checkpoints: Sequence[Checkpoint], what: str) -> float:
    """How much of the differences between controllers is the same in every state.

    `what` ("scores" or "returns") is centred within each checkpoint (what a ranking sees),
    and this is the R² of the centred values on the controller alone, 1 − SS_within/SS_total.
    Near 1 for the scores means they rank the controllers the same way whatever the state: a
    prior, not a judgement of the state; the returns' figure shows how much the state matters.
    """
    names = [n for c in checkpoints for n in c.candidates]
    parts = [getattr(c, what) - getattr(c, what).mean() for c in checkpoints]
    v = np.concatenate(parts) if parts else np.zeros(0)
    if len(v) < 2 or np.ptp(v) == 0:
        return float("nan")
    _, group = np.unique(names, return_inverse=True)
    means = np.bincount(group, v) / np.bincount(group)
    return float(1.0 - ((v - means[group]) ** 2).sum() / ((v - v.mean()) ** 2).sum())


def checkpoints_from_rows(rows: Sequence[dict]) -> list[Checkpoint]:
    """Rebuild checkpoints from `RankingReport.rows` (the CSV, or a worker's result)."""
    groups: dict[tuple[int, int], list[dict]] = {}
    for r in rows:
        groups.setdefault((int(r["seed"]), int(r["tick"])), []).append(r)
    out = []
    for (seed, tick), rs in sorted(groups.items()):
        times = [float(r["fall_time"]) if r["fall_time"] not in ("", None) else np.nan for r in rs]
        current = [r["controller"] for r in rs if _flag(r["current"])]
        out.append(
            Checkpoint(
                seed,
                tick,
                [r["controller"] for r in rs],
                np.array([float(r["score"]) for r in rs]),
                np.array([float(r["return"]) for r in rs]),
                np.array([_flag(r["fell"]) for r in rs]),
                np.array(times),
                current[0] if current else None,
            )
        )
    return out


def _flag(value) -> bool:
    return value is True or str(value) == "True"


def _mean(values: Sequence) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _nanmedian(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else float("nan")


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


def score_candidates(scorer: GlobalStabilizer, trunk, k: int) -> tuple[list[str], np.ndarray]:
    """The applicable Table 5 controllers at tick k and their scores, from the trunk's x and B
    (read right after its tick-k command)."""
    families = usable_families(trunk.motion.target(k))
    v, _ = scorer.learned.action_values(trunk.last_x)
    table = scorer.controller_scores(v, trunk.state.B, families)  # (families, levels)
    names = [f"{f}{lv}" for f in families for lv in range(1, table.shape[1] + 1)]
    return names, table.ravel().copy()


def rescore(checkpoints: Sequence[Checkpoint], spec: EpisodeSpec, model: str | None):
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
            if k not in new or new[k][0] != c.candidates:
                raise ValueError(
                    f"seed {seed} tick {k}: the rerun trunk does not reach this checkpoint "
                    "as recorded (another trunk, preset or code?)"
                )
            out.append(dataclasses.replace(c, scores=new[k][1]))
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
        # the same platform motion run_episode draws from the seed
        traj = generate_motion(
            spec.preset,
            episode_rngs(spec.seed)["platform"],
            spec.duration,
            dt,
            ImpactConfig(kind=spec.impact) if spec.impact else None,
        )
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
            for i, j in enumerate(range(k, k + n_win)):
                stance = targets.target(j).stance
                if set(stance) != set(plant.stance):
                    plant.set_stance(stance)
                cmd, vel = ctrl.command(traj.pose[j], traj.vel[j], traj.acc[j])
                reading = plant.step(
                    cmd, vel, traj.pose[j + 1], traj.vel[j + 1], traj.acc[j + 1], traj.push[j]
                )
                failed = plant.truth.failed
                rewards[i] = reward(targets.target(j + 1).theta, reading.joint_pos, span, failed)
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


def check_ranking(jobs: Sequence[RankingJob]) -> RankingReport:
    """All checkpoints of the given episodes, in one process (the CLI runs them in a pool)."""
    return RankingReport([c for job in jobs for c in check_episode(job)[0]])
