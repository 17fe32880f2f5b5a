"""Value learning per (action, formula) pair (Eq. 18, 20–21; docs/design.md#value-learning).

Eq. 20 as printed, Q_i ← Q_i + I α [r f(x,ψ_i) + γ Σ_h f(x',ψ_h) Q_h − Q_i], pulls *every* basis
toward the target whatever its affiliation (a basis far from x is still moved by −αQ_i) and
weights the reward but not the bootstrap. We use the soft-state-aggregation TD form instead:

    Q_i ← Q_i + α f̂_i(x) [r_jk + γ V_jk(x') − Q_i],   V_jk(x) = Σ_i f̂_i(x) Q_i,

which only moves the bases x belongs to, in proportion to f̂. Batched over the data it has the
fixed point D Q = Fᵀ r + γ Fᵀ N F' Q (D = diag Σ_t f̂_ti, N = non-terminal mask), so we stream the
transitions in batches of 10,000 into those sufficient statistics and then iterate
Q ← Q + α (D⁻¹(Fᵀr + γ P Q) − Q) until the largest change is below 1e-5 (a γ-contraction).
The bootstrap is this pair's own V_jk(x'): max-bootstrapping over formulas let a stiff
controller borrow another's future (docs/design.md#value-learning). Failure transitions
(r = −100) are terminal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.signal import lfilter

from gss.catalog import CONTROL_DT
from gss.learning.bases import GaussianBases

FAIL_REWARD = -100.0
DT = CONTROL_DT
DEFAULT_HORIZON = 0.5  # s; γ = exp(−dt/horizon) ≈ 0.990 at 5 ms (docs/design.md#value-learning)
BATCH = 10_000
TOL = 1e-5


def discount(horizon: float = DEFAULT_HORIZON, dt: float = DT) -> float:
    """γ per tick from a look-ahead horizon in seconds (γ = 0.9 per 5 ms tick is only ~50 ms)."""
    if horizon <= 0 or dt <= 0:
        raise ValueError("horizon and dt must be positive")
    return float(np.exp(-dt / horizon))


def reward_shares(b: np.ndarray, ddtheta: np.ndarray, indicator: np.ndarray) -> np.ndarray:
    """Eq. 21 weights: share_jk ∝ I_jk |b_j·θ̈| / ‖b_j‖, normalised to sum 1 per transition.

    b: (n, m, 12) mapping rows, ddtheta: (n, 12), indicator: (n, m, K) 0/1 → shares (n, m, K).
    A transition where every active formula has zero projection shares equally among them.
    """
    proj = np.abs(np.einsum("nmj,nj->nm", b, ddtheta))
    norm = np.linalg.norm(b, axis=2)
    w = np.divide(proj, norm, out=np.zeros_like(proj), where=norm > 0)
    wi = indicator * w[:, :, None]
    tot = wi.sum(axis=(1, 2), keepdims=True)
    cnt = indicator.sum(axis=(1, 2), keepdims=True)
    even = np.divide(indicator, cnt, out=np.zeros(indicator.shape), where=cnt > 0)
    return np.where(tot > 0, np.divide(wi, tot, out=np.zeros(wi.shape), where=tot > 0), even)


def indicator_from_levels(active: np.ndarray, level: np.ndarray, n_levels: int = 3) -> np.ndarray:
    """I (n, m, K) from per-tick active (n, m) 0/1 and level (n, m) in 1..K (0 = no formula)."""
    lv = np.asarray(level, dtype=int)
    ind = (lv[:, :, None] == np.arange(1, n_levels + 1)) & (np.asarray(active)[:, :, None] > 0)
    return ind.astype(float)


def discounted_returns(r: np.ndarray, episode: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = Σ_k γ^k r_{t+k} within each episode (a feature-selection target).

    See docs/design.md#feature-selection.

    One IIR filter (C loop) per episode over the reversed rewards.
    """
    r = np.asarray(r, dtype=float)
    out = np.empty_like(r)
    bounds = np.flatnonzero(np.diff(np.asarray(episode))) + 1
    for a, b in zip(np.r_[0, bounds], np.r_[bounds, len(r)], strict=True):  # per episode
        out[a:b] = lfilter([1.0], [1.0, -gamma], r[a:b][::-1])[::-1]
    return out


@dataclass
class PairValue:
    """One V_jk: its bases over its features and the per-basis values Q and data mass D."""

    features: np.ndarray  # indices into x
    bases: GaussianBases
    q: np.ndarray
    mass: np.ndarray
    iterations: int = 0
    converged: bool = False
    history: list[float] = field(default_factory=list)


def learn_values(
    s: np.ndarray,
    s_next: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    bases: GaussianBases,
    gamma: float,
    alpha: float = 1.0,
    top: int = 4,
    batch: int = BATCH,
    tol: float = TOL,
    max_iter: int = 20_000,
    q0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Soft-aggregation TD values Q (n_bases,) of one pair from its transitions.

    s, s_next: (n, d) feature vectors; reward: (n,) the pair's Eq. 21 share r_jk; terminal: (n,).
    Returns (Q, data mass per basis, iterations, converged). Bases with no mass keep Q = 0 and
    must be masked by the caller (see `supported`).
    """
    nb = len(bases)
    mass = np.zeros(nb)
    c = np.zeros(nb)
    p = sp.csr_matrix((nb, nb))
    for a in range(0, len(s), batch):  # stream: memory stays O(batch · top)
        f = bases.normalized(s[a : a + batch], top)
        fn = bases.normalized(s_next[a : a + batch], top)
        keep = ~np.asarray(terminal[a : a + batch], dtype=bool)
        mass += np.asarray(f.sum(axis=0)).ravel()
        c += f.T @ np.asarray(reward[a : a + batch], dtype=float)
        p = p + (f.T @ sp.diags(keep.astype(float)) @ fn)
    p = sp.csr_matrix(p)
    inv_mass = np.divide(1.0, mass, out=np.zeros(nb), where=mass > 0)
    cn = c * inv_mass
    pn = sp.csr_matrix(sp.diags(inv_mass) @ p)
    q = np.zeros(nb) if q0 is None else np.array(q0, dtype=float)
    it, converged = 0, False
    while it < max_iter:
        it += 1
        step = alpha * (cn + gamma * (pn @ q) - q)
        step[mass == 0] = 0.0
        q += step
        if np.max(np.abs(step), initial=0.0) < tol:
            converged = True
            break
    return q, mass, it, converged


def evaluate(
    q: np.ndarray, bases: GaussianBases, s: np.ndarray, top: int = 4, min_support: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """V(s) = Σ f̂ Q for a batch and its support mask (raw best affiliation ≥ min_support)."""
    v = bases.normalized(s, top) @ q
    return v, bases.supported(s, min_support)


def action_values(v: np.ndarray, supported: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 18 with masking: V_A (…, m) = max_k V_jk over supported formulas, and the argmax k.

    v, supported: (…, m, K). An action with no supported formula gets V_A = −inf, formula −1.
    """
    vm = np.where(supported, v, -np.inf)
    k = np.argmax(vm, axis=-1)
    va = vm.max(axis=-1)
    return va, np.where(np.isfinite(va), k, -1)


def fit_pairs(
    x: np.ndarray,
    x_next: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    indicator: np.ndarray,
    shares: np.ndarray,
    features: Sequence[Sequence[int]],
    scale: np.ndarray,
    gamma: float,
    threshold: float = 0.3,
    top: int = 4,
    max_bases: int = 50_000,
    rng: np.random.Generator | None = None,
) -> list[list[PairValue | None]]:
    """Grow bases and learn V_jk for every (action j, formula k) from transitions of x (113).

    indicator, shares: (n, m, K); features[j]: the variables of action j (shared by its levels,
    as in Table 7); scale: (113,) per-variable basis width. Pairs with no data get None.
    Bases grow over the pair's samples in a random order (`rng`), so a basis cap is shared
    fairly by all the episodes instead of going to the first files read.
    """
    rng = rng or np.random.default_rng(0)
    n, m, kk = indicator.shape
    out: list[list[PairValue | None]] = [[None] * kk for _ in range(m)]
    r_jk = reward[:, None, None] * shares
    for j in range(m):  # loop over the 105 functions, never over samples
        feat = np.asarray(features[j], dtype=int)
        for k in range(kk):
            rows = np.flatnonzero(indicator[:, j, k] > 0)
            if len(rows) == 0:
                continue
            s, sn = x[rows][:, feat], x_next[rows][:, feat]
            bases = GaussianBases(scale[feat], threshold=threshold, max_bases=max_bases)
            bases.fit(s[rng.permutation(len(s))])
            q, mass, it, ok = learn_values(
                s, sn, r_jk[rows, j, k], terminal[rows], bases, gamma, top=top
            )
            out[j][k] = PairValue(feat, bases, q, mass, it, ok)
    return out
