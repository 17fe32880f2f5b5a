"""Action selection (Eq. 16–17): n of m actions maximising Σ V_A − ω_C sᵀ C s, AB well conditioned.

s is the 0/1 indicator of the chosen actions (A ᵀ1 in Eq. 16) and C the mutual influence of
Eq. 15 (diagonal 1, so sᵀCs = n + 2 Σ_{i<j∈S} c_ij). The rank condition of Eq. 17 is enforced as
cond(AB) ≤ `cond_max`, the same bound the control law uses. Search: greedy construction (the
partial selection must stay within the bound: deleting rows never lowers the condition number,
so an infeasible partial selection cannot become feasible) followed by best-improvement pairwise
swaps, all candidate gains evaluated as arrays. `exhaustive` is the reference for small cases.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from gss.control.control_law import COND_MAX, mutual_influence

UNSUPPORTED_PENALTY = 1e6  # non-finite V_A (no data support) → chosen only when unavoidable


@dataclass
class Choice:
    selected: np.ndarray  # (n,) sorted action indices
    objective: float  # E_A of Eq. 16
    cond: float  # condition number of AB (n × n_joints rows, via singular values)
    feasible: bool  # cond ≤ cond_max


def _cond(rows: np.ndarray) -> float:
    s = np.linalg.svd(rows, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def _clean_values(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    finite = np.isfinite(v)
    if finite.all():
        return v
    low = v[finite].min() if finite.any() else 0.0
    return np.where(finite, v, low - UNSUPPORTED_PENALTY)


def objective(v: np.ndarray, c: np.ndarray, selected: np.ndarray, omega: float) -> float:
    """E_A = V·s − ω sᵀ C s (Eq. 16)."""
    s = np.zeros(len(v))
    s[selected] = 1.0
    return float(v @ s - omega * s @ c @ s)


def select_actions(
    v: np.ndarray,
    b: np.ndarray,
    n: int = 12,
    omega: float = 1.0,
    cond_max: float = COND_MAX,
    max_swaps: int = 200,
    starts: int = 1,
    required: np.ndarray | None = None,
) -> Choice:
    """Greedy + pairwise-swap solution of Eq. 17 for values v (m,) and mapping rows b (m, 12).

    `starts` > 1 repeats the search with each of the best `starts` single actions forced first
    and keeps the best result: the quadratic term makes single-swap local optima common
    (≈ 8 % of random 3-of-7 cases from one start); starts = m matched exhaustive search.
    `required` actions are always in the selection (a stance constraint) and never swapped out.
    """
    v = _clean_values(v)
    m = len(v)
    if n > m:
        raise ValueError(f"cannot choose {n} of {m} actions")
    req = np.zeros(m, dtype=bool)
    if required is not None:
        req[np.asarray(required, dtype=int)] = True
    if req.sum() > n:
        raise ValueError(f"{int(req.sum())} required actions do not fit in {n}")
    c = mutual_influence(b)
    diag = np.diag(c)
    order = [int(j) for j in np.argsort(-(v - omega * diag)) if not req[j]]
    firsts = [None] + order[: max(0, starts - 1)]
    best: Choice | None = None
    for first in firsts:
        ch = _search(v, b, c, diag, n, omega, cond_max, max_swaps, first, req)
        if best is None or (ch.feasible, ch.objective) > (best.feasible, best.objective + 1e-12):
            best = ch
    assert best is not None
    return best


def _search(v, b, c, diag, n, omega, cond_max, max_swaps, first, req) -> Choice:
    m = len(v)
    chosen = req.copy()
    cs = c[:, req].sum(axis=1)  # (C s)_i for the current selection
    if first is not None:
        chosen[first] = True
        cs += c[:, first]
    for _ in range(n - int(chosen.sum())):
        gain = v - omega * (2.0 * cs + diag)
        gain[chosen] = -np.inf
        placed = False
        for j in np.argsort(-gain):  # usually the first candidate is feasible
            if chosen[j]:
                break
            trial = np.flatnonzero(chosen)
            if _cond(b[np.append(trial, j)]) <= cond_max:
                chosen[j] = True
                cs += c[:, j]
                placed = True
                break
        if not placed:  # nothing keeps the bound: take the best gain, report infeasible
            j = int(np.argmax(gain))
            chosen[j] = True
            cs += c[:, j]
    for _ in range(max_swaps):
        sel, out = np.flatnonzero(chosen & ~req), np.flatnonzero(~chosen)
        if len(out) == 0 or len(sel) == 0:
            break
        # ΔE for swapping i ∈ S out and j ∉ S in, all pairs at once
        d = (
            v[out][None, :]
            - v[sel][:, None]
            - omega
            * (
                diag[out][None, :]
                + diag[sel][:, None]
                - 2.0 * cs[sel][:, None]
                + 2.0 * cs[out][None, :]
                - 2.0 * c[np.ix_(sel, out)]
            )
        )
        order = np.argsort(-d, axis=None)
        improved = False
        for flat in order:
            gain = d.flat[flat]
            if gain <= 1e-12:
                break
            a, bb = divmod(int(flat), len(out))
            i, j = sel[a], out[bb]
            trial = np.append(np.flatnonzero(chosen & (np.arange(m) != i)), j)
            if _cond(b[trial]) <= cond_max:
                chosen[i], chosen[j] = False, True
                cs += c[:, j] - c[:, i]
                improved = True
                break
        if not improved:
            break
    sel = np.flatnonzero(chosen)
    k = _cond(b[sel])
    return Choice(sel, objective(v, c, sel, omega), k, k <= cond_max)


def exhaustive(
    v: np.ndarray,
    b: np.ndarray,
    n: int,
    omega: float = 1.0,
    cond_max: float = COND_MAX,
    required: np.ndarray | None = None,
) -> Choice:
    """Best feasible selection by enumerating all C(m, n) subsets (small cases only)."""
    v = _clean_values(v)
    c = mutual_influence(b)
    combos = np.array(list(combinations(range(len(v)), n)))
    if required is not None:
        combos = combos[np.isin(combos, required).sum(axis=1) == len(np.unique(required))]
    if len(combos) > 2_000_000:
        raise ValueError("too many subsets for exhaustive search")
    s = np.zeros((len(combos), len(v)))
    np.put_along_axis(s, combos, 1.0, axis=1)
    e = s @ v - omega * np.einsum("ki,ij,kj->k", s, c, s)
    sv = np.linalg.svd(b[combos], compute_uv=False)
    with np.errstate(divide="ignore"):
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
    feas = cond <= cond_max
    pool = np.flatnonzero(feas) if feas.any() else np.arange(len(combos))
    best = pool[np.argmax(e[pool])]
    return Choice(combos[best], float(e[best]), float(cond[best]), bool(feas[best]))
