"""Feature selection per value/mapping function, for RAFS (docs/design.md#feature-selection).

Forward mRMR selection: at each step add the variable maximising relevance I(x_i; y) minus its
mean redundancy I(x_i; x_s) with the variables already chosen. Mutual information is estimated
on equal-frequency bins so that scale and units of the 113 variables do not matter, and all
candidate variables are scored in one `bincount` (no loop over variables or samples).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

MAX_FEATURES = 12


@dataclass(frozen=True)
class Selection:
    """Chosen variable indices in selection order, their mRMR scores and plain relevance."""

    indices: list[int]
    scores: list[float]
    relevance: np.ndarray  # (p,) I(x_i; y) of every candidate, nats


def quantile_codes(x: np.ndarray, n_bins: int) -> np.ndarray:
    """Equal-frequency bin codes (n,) or (n, p) → int codes in [0, n_bins).

    Ties (e.g. a 0/1 contact flag) collapse into fewer occupied bins, which is what MI needs.
    """
    x = np.asarray(x, dtype=float)
    one_d = x.ndim == 1
    x2 = x[:, None] if one_d else x
    qs = np.linspace(0.0, 1.0, n_bins + 1)[1:-1]
    edges = np.quantile(x2, qs, axis=0)  # (n_bins-1, p)
    # code = number of interior edges strictly below the value (vectorised searchsorted per column)
    codes = (x2[:, None, :] > edges[None, :, :]).sum(axis=1).astype(np.int64)
    return codes[:, 0] if one_d else codes


def mutual_information(codes: np.ndarray, target: np.ndarray, n_bins: int) -> np.ndarray:
    """I(code_i; target) for every column of `codes` (n, p) at once, Miller–Madow corrected.

    The correction removes the positive small-sample bias so that pure-noise variables score ≈ 0
    and the stopping rule (score ≤ 0) means something.
    """
    n, p = codes.shape
    flat = (np.arange(p)[None, :] * n_bins + codes) * n_bins + target[:, None]
    joint = np.bincount(flat.ravel(), minlength=p * n_bins * n_bins).reshape(p, n_bins, n_bins)
    pxy = joint / n
    px = pxy.sum(axis=2, keepdims=True)
    py = pxy.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(pxy > 0, pxy * np.log(pxy / (px * py)), 0.0)
    mi = terms.sum(axis=(1, 2))
    bxy = (joint > 0).sum(axis=(1, 2))
    bx = (px[:, :, 0] > 0).sum(axis=1)
    by = (py[:, 0, :] > 0).sum(axis=1)
    mi -= (bxy - bx - by + 1) / (2.0 * n)
    return mi


def select_features(
    x: np.ndarray,
    y: np.ndarray,
    k: int = 6,
    n_bins: int = 16,
    max_samples: int = 50_000,
    min_score: float = 0.0,
    candidates: Sequence[int] | None = None,
    rng: np.random.Generator | None = None,
) -> Selection:
    """Forward mRMR (relevance − mean redundancy) selection of up to k ≤ 12 columns of x for y.

    x: (n, p) variables, y: (n,) target (e.g. observed discounted return). Stops early when the
    best remaining score is ≤ `min_score` (nothing informative is left). Subsamples to
    `max_samples` rows: binned MI is stable long before 10⁶ rows and this keeps it O(p·n).
    """
    if not 1 <= k <= MAX_FEATURES:
        raise ValueError(f"k must be in 1..{MAX_FEATURES}, got {k}")
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f"x must be (n, p) and y (n,), got {x.shape} and {y.shape}")
    if x.shape[0] > max_samples:
        rng = rng or np.random.default_rng(0)
        rows = rng.choice(x.shape[0], max_samples, replace=False)
        x, y = x[rows], y[rows]
    cand = np.arange(x.shape[1]) if candidates is None else np.asarray(candidates, dtype=int)
    codes = quantile_codes(x[:, cand], n_bins)
    relevance = mutual_information(codes, quantile_codes(y, n_bins), n_bins)
    redundancy_sum = np.zeros(len(cand))
    chosen: list[int] = []
    scores: list[float] = []
    available = np.ones(len(cand), dtype=bool)
    for step in range(min(k, len(cand))):
        score = relevance - (redundancy_sum / step if step else 0.0)
        score = np.where(available, score, -np.inf)
        best = int(np.argmax(score))
        if not np.isfinite(score[best]) or score[best] <= min_score:
            break
        chosen.append(best)
        scores.append(float(score[best]))
        available[best] = False
        redundancy_sum += mutual_information(codes, codes[:, best], n_bins)
    full_rel = np.zeros(x.shape[1])
    full_rel[cand] = relevance
    return Selection([int(cand[c]) for c in chosen], scores, full_rel)


def report(
    selected: Mapping[str, Sequence[int]],
    names: Sequence[str],
    n_bases: Mapping[str, Sequence[int]] | None = None,
    rows: str = "functions",
) -> str:
    """Table 7-style text: per function the chosen variables (and basis counts per level);
    ``rows`` says what a row counts in the closing line, so its total is not misread."""
    width = max([len("function")] + [len(f) for f in selected])
    lines = [f"{'function':<{width}}  selected state variables" + ("  | bases" if n_bases else "")]
    lines.append("-" * len(lines[0]))
    total = 0
    for func, idx in selected.items():
        total += len(idx)
        row = f"{func:<{width}}  " + ", ".join(names[i] for i in idx)
        if n_bases and func in n_bases:
            row += "  | " + " / ".join(str(int(b)) for b in n_bases[func])
        lines.append(row)
    n_func = max(len(selected), 1)
    lines.append(f"{len(selected)} {rows}, {total} variables ({total / n_func:.1f} each)")
    return "\n".join(lines)
