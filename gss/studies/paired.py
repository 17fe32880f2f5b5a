"""Paired statistics for comparisons on the same seeds or the same platform futures.

Two controllers run on the same seeds are compared seed by seed: only the seeds where they
differ say anything (McNemar), and the difference of success rates gets a paired bootstrap
interval. Rollouts from one state under the same K futures are compared future by future (a t
interval of the mean paired difference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest
from scipy.stats import t as student_t


@dataclass(frozen=True)
class PairedComparison:
    """A against B on the same pairs: the difference of means and its 95 % interval."""

    n: int
    a_wins: int  # pairs where A succeeded and B did not (or A's value is larger)
    b_wins: int
    difference: float  # mean(A) − mean(B)
    low: float
    high: float
    p_value: float  # exact McNemar (two-sided) on the discordant pairs

    def text(self) -> str:
        return (
            f"{100 * self.difference:+.1f} points [{100 * self.low:+.1f}, {100 * self.high:+.1f}]"
            f" (95 %, paired bootstrap; {self.a_wins} won, {self.b_wins} lost, "
            f"McNemar p = {self.p_value:.3g})"
        )


def mcnemar_p(a_wins: int, b_wins: int) -> float:
    """Exact two-sided McNemar p: the discordant pairs against a fair coin (1 when none)."""
    n = a_wins + b_wins
    return 1.0 if n == 0 else float(binomtest(a_wins, n, 0.5).pvalue)


def bootstrap_interval(
    d: np.ndarray, resamples: int = 10_000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile interval of the mean of paired differences `d`, pairs resampled."""
    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, (resamples, d.size))].mean(axis=1)
    tail = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [tail, 1.0 - tail])
    return float(lo), float(hi)


def compare_success(a: np.ndarray, b: np.ndarray, resamples: int = 10_000) -> PairedComparison:
    """Success flags of A and B on the same seeds (same order)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"need two flag vectors of one length, got {a.shape} and {b.shape}")
    wins, losses = int(np.sum(a & ~b)), int(np.sum(~a & b))
    d = a.astype(float) - b.astype(float)
    lo, hi = bootstrap_interval(d, resamples)
    return PairedComparison(a.size, wins, losses, float(d.mean()), lo, hi, mcnemar_p(wins, losses))


def mean_interval(d: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): Student's t interval of the mean of paired differences.

    One difference gives an unbounded interval; identical differences a zero-width one."""
    d = np.asarray(d, dtype=float)
    m = float(d.mean())
    if d.size < 2:
        return m, -np.inf, np.inf
    half = float(student_t.ppf(0.5 + level / 2.0, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size))
    return m, m - half, m + half
