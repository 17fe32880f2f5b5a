"""Paired statistics against hand-computed cases (gss.studies.paired)."""

from __future__ import annotations

import numpy as np
import pytest

from gss.studies.paired import bootstrap_interval, compare_success, mcnemar_p, mean_interval


def test_mcnemar_is_the_exact_binomial_of_the_discordant_pairs():
    assert mcnemar_p(5, 0) == pytest.approx(2 / 32)  # both tails of 5 heads in 5
    assert mcnemar_p(3, 3) == pytest.approx(1.0)
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(8, 1) == pytest.approx(2 * (1 + 9) / 512)  # P(≤1 of 9) twice


def test_success_comparison_counts_won_and_lost_seeds():
    a = np.array([1, 1, 1, 0, 1, 0, 1, 1], bool)
    b = np.array([1, 0, 0, 0, 1, 1, 0, 1], bool)
    c = compare_success(a, b)
    assert (c.n, c.a_wins, c.b_wins) == (8, 3, 1)
    assert c.difference == pytest.approx(2 / 8)
    assert c.low <= c.difference <= c.high
    assert c.p_value == pytest.approx(mcnemar_p(3, 1))
    assert "+25.0 points" in c.text()
    with pytest.raises(ValueError):
        compare_success(a, b[:3])


def test_identical_runs_differ_by_exactly_nothing():
    a = np.array([1, 0, 1, 1], bool)
    c = compare_success(a, a)
    assert (c.difference, c.low, c.high, c.p_value) == (0.0, 0.0, 0.0, 1.0)


def test_bootstrap_interval_of_a_known_mean():
    rng = np.random.default_rng(0)
    d = rng.normal(0.3, 1.0, 400)
    lo, hi = bootstrap_interval(d)
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    assert lo == pytest.approx(d.mean() - half, abs=0.02)
    assert hi == pytest.approx(d.mean() + half, abs=0.02)


def test_t_interval_by_hand():
    m, lo, hi = mean_interval(np.array([1.0, 2.0, 3.0]))
    half = 4.302652729911275 / np.sqrt(3)  # t(0.975, 2) × sd 1 / √3
    assert (m, lo, hi) == pytest.approx((2.0, 2.0 - half, 2.0 + half))
    assert mean_interval(np.array([5.0])) == (5.0, -np.inf, np.inf)
    assert mean_interval(np.full(4, 0.5)) == (0.5, 0.5, 0.5)
