"""Branched episodes' checkpoints and what they say of the scores (docs/design.md#action-selection).

A checkpoint holds, for one saved state, each candidate controller's Eq. 16 score and its
rollout's discounted return and fall (`gss.studies.ranking_check` makes them). Per checkpoint:
the scores' rank correlation with the returns, whether the top-scored controller is the best and
the return it gives up (regret); in "critical" states (some candidates fall within the window,
some stand) whether the top-scored one stands, against one drawn at random and against the
single controller that stands there most often; over all pairs, how well the scores separate
falls from survivals (AUC), how much of the differences between controllers is the same in
every state, in scores and in returns, and each controller's score bias (median return − score):
Eq. 16 sums per-action shares, and a family whose actions are over-valued is over-scored as a
whole.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr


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
            # per controller, median(return − score): equal biases would not change a ranking
            "score_bias": score_bias(cps),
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
        for key, text in labels:
            lines.append(f"{text:55s} {s[key]:7.3f}")
            if key == "critical_best_fixed_stands" and s["critical_best_fixed"]:
                lines[-1] += f"  ({s['critical_best_fixed']})"
        bias = s["score_bias"]
        if bias:
            over, under = min(bias, key=bias.__getitem__), max(bias, key=bias.__getitem__)
            spread = bias[under] - bias[over]
            label = "controllers' score bias (median return − score), spread"
            lines.append(
                f"{label:55s} "
                f"{spread:7.3f}  (most over-scored {over} {bias[over]:+.1f}, "
                f"most under-scored {under} {bias[under]:+.1f})"
            )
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

    def plot(self, path: str | Path) -> None:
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


def _per_controller(
    checkpoints: Sequence[Checkpoint], values: Callable[[Checkpoint], np.ndarray]
) -> dict[str, list[float]]:
    """Each candidate's values (one per checkpoint it was tried in), by controller name."""
    out: dict[str, list[float]] = {}
    for c in checkpoints:
        for name, v in zip(c.candidates, values(c), strict=True):
            out.setdefault(name, []).append(float(v))
    return out


def _stand_rates(critical: Sequence[Checkpoint]) -> dict[str, float]:
    """Per controller, the fraction of the critical states it was tried in where it stood."""
    stood = _per_controller(critical, lambda c: ~c.fell)
    return {name: float(np.mean(v)) for name, v in stood.items()}


def score_bias(checkpoints: Sequence[Checkpoint]) -> dict[str, float]:
    """Per controller, the median of rollout return minus score over the states it was tried in.

    A value predicts the return, so each bias should be near 0. Biases that differ between
    controllers shift the ranking by the controller alone, whatever the state.
    """
    gaps = _per_controller(checkpoints, lambda c: c.returns - c.scores)
    return {name: float(np.median(v)) for name, v in gaps.items()}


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
