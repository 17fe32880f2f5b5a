"""mRMR feature selection recovers informative variables among noise."""

from __future__ import annotations

import numpy as np

from gss.learning.features import report, select_features


def test_recovers_informative_among_noise():
    rng = np.random.default_rng(0)
    n, p = 20_000, 40
    x = rng.normal(size=(n, p))
    x[:, 30] = rng.integers(0, 2, n)  # a discrete (contact-like) noise column
    y = np.sin(2 * x[:, 4]) + x[:, 17] ** 2 + 0.8 * x[:, 33] + 0.1 * rng.normal(size=n)
    sel = select_features(x, y, k=6)
    assert set(sel.indices[:3]) == {4, 17, 33}
    assert all(s > 0 for s in sel.scores)
    noise = np.delete(sel.relevance, [4, 17, 33])
    assert noise.max() < 0.3 * sel.relevance[[4, 17, 33]].min()


def test_redundant_copy_is_not_chosen_early():
    rng = np.random.default_rng(1)
    n = 20_000
    x = rng.normal(size=(n, 10))
    x[:, 1] = x[:, 0] + 0.05 * rng.normal(size=n)  # near copy of the strongest variable
    y = 1.5 * x[:, 0] + x[:, 6] + 0.1 * rng.normal(size=n)
    sel = select_features(x, y, k=3)
    assert sel.indices[0] in (0, 1)
    assert sel.indices[1] == 6


def test_report_lists_names():
    text = report(
        {"torso_x/L1": [0, 2]}, ["theta.a", "theta.b", "x_zmp"], {"torso_x/L1": [10, 12, 9]}
    )
    assert "theta.a, x_zmp" in text and "10 / 12 / 9" in text
