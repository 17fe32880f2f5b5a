"""Gaussian bases: growth, sparse affiliations, normalisation, support masks."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from gss.learning.bases import BasisBank, GaussianBases


def _data(n=20_000, d=2, seed=0):
    return np.random.default_rng(seed).normal(size=(n, d))


def test_growth_stops_on_repeated_data():
    x = _data()
    g = GaussianBases(np.full(2, 0.5)).fit(x)
    n1 = len(g)
    g.fit(x, epochs=3)
    n4 = len(g)
    g.fit(x)
    assert 10 < n1 < 2000
    assert n4 - n1 <= 0.02 * n1
    assert len(g) == n4  # a further pass adds nothing


def test_every_sample_covered_after_fit():
    x = _data(5000)
    g = GaussianBases(np.full(2, 0.3), threshold=0.3).fit(x, epochs=2)
    best, _ = g.best(x)
    assert np.mean(best >= g.threshold) > 0.99


def test_affiliations_sparse_and_normalised():
    x = _data()
    g = GaussianBases(np.full(2, 0.3)).fit(x)
    f = g.affiliations(x[:3000], top=4)
    assert sp.isspmatrix_csr(f) and f.shape == (3000, len(g))
    assert f.getnnz(axis=1).max() <= 4 and f.data.max() <= 1.0
    fh = g.normalized(x[:3000], top=4)
    np.testing.assert_allclose(np.asarray(fh.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    # raw values are exactly Eq. 10 for the stored mean/covariance
    r, c = f.nonzero()
    diff = x[r] - g.means[c]
    m = np.einsum("nd,nde,ne->n", diff, np.linalg.inv(g.cov[c]), diff)
    np.testing.assert_allclose(np.asarray(f[r, c]).ravel(), np.exp(-0.5 * m), rtol=1e-9)


def test_support_mask():
    x = _data()
    g = GaussianBases(np.full(2, 0.3)).fit(x)
    far = np.array([[8.0, 8.0], [-9.0, 0.0]])
    assert g.supported(x[:100]).all()
    assert not g.supported(far).any()
    assert g.normalized(far).nnz == 0  # empty rows, not NaN


def test_bank_matches_per_function():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(4000, 6))
    g1 = GaussianBases(np.full(2, 0.5)).fit(x[:, [0, 3]])
    g2 = GaussianBases(np.full(3, 0.7)).fit(x[:, [1, 2, 5]])
    bank = BasisBank([([0, 3], g1), ([1, 2, 5], g2)], n_vars=6)
    probe = x[7]
    raw = bank.raw(probe)
    full1 = g1.affiliations(probe[[0, 3]][None], top=len(g1)).toarray().ravel()
    near = full1 > 1e-3  # far bases are screened out (affiliation < 1e-4 → 0)
    np.testing.assert_allclose(raw[: len(g1)][near], full1[near], rtol=1e-5)  # float32 path
    np.testing.assert_allclose(raw[: len(g1)], full1, atol=1.1e-4)
    lone = probe.copy()
    lone[0] = x[:, 0].max() + 1.0  # beyond most bases of g1 along one variable
    exact = g1.affiliations(lone[[0, 3]][None], top=len(g1)).toarray().ravel()
    screened = bank.raw(lone)[: len(g1)]
    assert np.count_nonzero(screened) < np.count_nonzero(exact)  # the screen skipped some
    np.testing.assert_allclose(screened, exact, atol=1.1e-4)
    assert bank.group_sum(raw).shape == (2,)


def test_bank_round_trips_and_rejects_mixed_features():
    """A group's bases share one feature list (raw() gathers x per group); a file that breaks
    that is refused, not evaluated wrongly."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(2000, 4))
    g1 = GaussianBases(np.full(2, 0.5)).fit(x[:, [0, 1]])
    g2 = GaussianBases(np.full(2, 0.5)).fit(x[:, [2, 3]])
    bank = BasisBank([([0, 1], g1), ([2, 3], g2)], n_vars=4)
    again = BasisBank.from_arrays(**bank.to_arrays(), n_vars=4)
    np.testing.assert_array_equal(again.raw(x[5]), bank.raw(x[5]))
    arrays = bank.to_arrays()
    arrays["gather"] = arrays["gather"].copy()
    arrays["gather"][1] = [2, 3]  # second basis of group 0 reads group 1's variables
    with pytest.raises(ValueError, match="inconsistent basis bank"):
        BasisBank.from_arrays(**arrays, n_vars=4)
