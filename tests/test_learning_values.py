"""Value learning (Eq. 18, 20–21) on a Markov chain with known discounted values."""

from __future__ import annotations

import numpy as np
import pytest

from gss.learning.bases import GaussianBases
from gss.learning.values import (
    FAIL_REWARD,
    action_values,
    discount,
    discounted_returns,
    evaluate,
    fit_pairs,
    indicator_from_levels,
    learn_values,
    reward_shares,
)

N = 10
P_RIGHT = 0.6


def _chain(rng, per_state=2000):
    """Random walk on 0..N-1 (reflect at 0); stepping into N-1 is a failure (−100, terminal)."""
    s = np.repeat(np.arange(N - 1), per_state)
    step = np.where(rng.random(len(s)) < P_RIGHT, 1, -1)
    sn = np.maximum(s + step, 0)
    term = sn == N - 1
    r = np.where(term, FAIL_REWARD, 1.0)
    return s, sn, r, term


def _analytic(s, sn, r, term, gamma, empirical):
    """V = (I − γ P_nt)⁻¹ R̄ for the true chain or for the empirical one from the samples."""
    n = N - 1
    if empirical:
        p = np.zeros((n, N))
        np.add.at(p, (s, sn), 1.0)
        rbar = np.bincount(s, weights=r, minlength=n) / np.bincount(s, minlength=n)
        p /= p.sum(axis=1, keepdims=True)
    else:
        p = np.zeros((n, N))
        for i in range(n):
            p[i, i + 1] += P_RIGHT
            p[i, max(i - 1, 0)] += 1 - P_RIGHT
        rbar = p[:, N - 1] * FAIL_REWARD + (1 - p[:, N - 1]) * 1.0
    return np.linalg.solve(np.eye(n) - gamma * p[:, :n], rbar)


def test_chain_values_tabular_exact():
    """Features = the bare state coordinate: one basis per state, neighbours 10 widths apart
    (affiliation e^-50), so soft aggregation is tabular and V must equal the empirical chain's
    solution up to the stopping rule: |ΔQ| < 1e-5 → error ≤ 1e-5·γ/(1−γ) ≈ 1e-4."""
    rng = np.random.default_rng(0)
    s, sn, r, term = _chain(rng)
    gamma = discount(0.05)  # ≈ 0.905: a short horizon keeps the chain's values well spread
    x, xn = s[:, None].astype(float), sn[:, None].astype(float)
    bases = GaussianBases([0.1], threshold=0.3).fit(x)
    assert len(bases) == N - 1
    q, mass, it, ok = learn_values(x, xn, r, term, bases, gamma)
    assert ok
    v, sup = evaluate(q, bases, np.arange(N - 1, dtype=float)[:, None])
    assert sup.all()
    np.testing.assert_allclose(v, _analytic(s, sn, r, term, gamma, True), atol=2e-4)


def test_chain_values_match_analytic():
    """Jittered coordinate (several bases per state, each seeing a subsample): compare with
    the true chain within sampling error: 2000 samples per state give transition
    frequencies ±1.1 % (1σ); values span ~80, so 3 % of the range is well above 2σ."""
    rng = np.random.default_rng(0)
    s, sn, r, term = _chain(rng)
    gamma = discount(0.05)
    jit = rng.uniform(-0.1, 0.1, (2, len(s)))
    x, xn = (s + jit[0])[:, None], (sn + jit[1])[:, None]
    bases = GaussianBases([0.1], threshold=0.3).fit(x)
    q, mass, it, ok = learn_values(x, xn, r, term, bases, gamma)
    assert ok and it < 20_000
    v, sup = evaluate(q, bases, np.arange(N - 1, dtype=float)[:, None])
    assert sup.all()
    true = _analytic(s, sn, r, term, gamma, False)
    np.testing.assert_allclose(v, true, atol=0.03 * np.ptp(true))


def test_terminal_not_bootstrapped():
    x = np.zeros((100, 1))
    bases = GaussianBases([0.1]).fit(x)
    q, *_ = learn_values(x, x, np.full(100, FAIL_REWARD), np.ones(100, bool), bases, 0.99)
    np.testing.assert_allclose(q, FAIL_REWARD)  # no γV(x') = γ(−100) term added


def test_discount_from_horizon():
    assert discount() == pytest.approx(np.exp(-0.01))
    assert discount(0.5) == pytest.approx(0.99005, abs=1e-5)


def test_reward_shares_eq21():
    rng = np.random.default_rng(0)
    b = rng.normal(size=(5, 4, 12))
    dd = rng.normal(size=(5, 12))
    ind = indicator_from_levels(np.array([[1, 1, 0, 1]] * 5), np.array([[1, 3, 2, 0]] * 5))
    w = reward_shares(b, dd, ind)
    np.testing.assert_allclose(w.sum(axis=(1, 2)), 1.0)
    assert np.all(w[ind == 0] == 0)
    proj = np.abs(np.einsum("nmj,nj->nm", b, dd)) / np.linalg.norm(b, axis=2)
    np.testing.assert_allclose(w[:, 0, 0] / w[:, 1, 2], proj[:, 0] / proj[:, 1])


def test_action_values_masking():
    v = np.array([[1.0, 5.0, 2.0], [3.0, 0.0, 9.0]])
    sup = np.array([[True, False, True], [False, False, False]])
    va, k = action_values(v, sup)
    assert va[0] == 2.0 and k[0] == 2
    assert va[1] == -np.inf and k[1] == -1


def test_discounted_returns_per_episode():
    g = discounted_returns(np.array([1.0, 1.0, 1.0, 2.0, 2.0]), np.array([0, 0, 0, 1, 1]), 0.5)
    np.testing.assert_allclose(g, [1.75, 1.5, 1.0, 3.0, 2.0])


def test_fit_pairs_end_to_end():
    rng = np.random.default_rng(1)
    n, m = 3000, 2
    x = rng.normal(size=(n, 5))
    xn = x + 0.01 * rng.normal(size=(n, 5))
    active = np.ones((n, m))
    level = rng.integers(1, 4, (n, m))
    ind = indicator_from_levels(active, level)
    shares = ind / ind.sum(axis=(1, 2), keepdims=True)
    r = 1.0 - 0.1 * x[:, 0] ** 2
    out = fit_pairs(x, xn, r, np.zeros(n, bool), ind, shares, [[0, 1], [2]], np.full(5, 0.5), 0.9)
    assert all(p is not None and p.converged for row in out for p in row)
    assert out[0][0].q.shape == (len(out[0][0].bases),)


def _countdown_values(weight: float, horizon: float = 0.5) -> tuple[np.ndarray, float]:
    """A stiff controller that tracks perfectly (Eq. 19 r = 1) and falls after k ticks, and a
    balancing one that moves its joints (r = 0.87, docs/design.md#reward-weighting) and never
    falls: their values at k ticks from the stiff one's fall, learned tabularly from the
    weighted reward."""
    from gss.learning.train import weighted_reward

    gamma = discount(horizon)
    k = np.arange(1, 801, dtype=float)  # ticks to the fall: up to 4 s
    term = k == 1
    r = weighted_reward(np.where(term, FAIL_REWARD, 1.0), term, weight)
    x, xn = k[:, None], np.maximum(k - 1, 1)[:, None]
    bases = GaussianBases([0.1], threshold=0.3).fit(x)
    q, _, _, ok = learn_values(x, xn, r, term, bases, gamma, max_iter=100_000)
    assert ok
    stiff, _ = evaluate(q, bases, x)
    rb = weighted_reward(np.full(1, 0.87), np.zeros(1, bool), weight)[0]
    return stiff, rb / (1 - gamma)


def test_value_ranks_balancing_above_stiff_before_a_fall():
    """Eq. 19 as printed (weight 1) prefers the stiff controller until ~1.4 s before its fall at
    a 0.5 s horizon; weighting tracking by 0.1 makes the balancing one rank higher from ~2.5 s
    out (hand-computed: V_stiff = (1 − γᵏ)/(1 − γ) − 100 γᵏ, V_bal = r'/(1 − γ))."""
    gamma = discount(0.5)
    ticks = np.arange(1, 801)
    for weight in (1.0, 0.1):
        stiff, balancing = _countdown_values(weight)
        hand = (1 - gamma ** (ticks - 1)) / (1 - gamma) - 100 * gamma ** (ticks - 1)
        np.testing.assert_allclose(stiff, hand, atol=1e-2)
        prefers_balancing = ticks[stiff < balancing] * 0.005  # seconds before the fall
        if weight == 1.0:
            assert 1.2 < prefers_balancing.max() < 1.6
        else:
            assert 2.3 < prefers_balancing.max() < 2.8


def test_weighted_reward_keeps_failures_and_eq19_at_weight_one():
    from gss.learning.train import TrainConfig, weighted_reward

    r = np.array([0.9, 0.5, FAIL_REWARD])
    term = np.array([False, False, True])
    np.testing.assert_array_equal(weighted_reward(r, term, 1.0), r)
    np.testing.assert_allclose(weighted_reward(r, term, 0.1), [0.99, 0.95, FAIL_REWARD])
    np.testing.assert_allclose(weighted_reward(r, term, 0.0), [1.0, 1.0, FAIL_REWARD])
    with pytest.raises(ValueError):
        TrainConfig(tracking_weight=1.5).validate()
