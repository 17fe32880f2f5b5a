"""RBF joint mapping (Eq. 22–30) recovers a known piecewise-linear map."""

from __future__ import annotations

import numpy as np

from gss.learning.rbf_mapping import cosine_similarity, fit_local_linear, fit_mapping

E = np.eye(12)


def _truth(x):
    """Action 0: rows piecewise constant in x0 (switch at 0); action 1: rows linear in x1;
    action 2: rows depend on x2 and x3 jointly (a rotation in the joint-0/1 plane)."""
    b = np.zeros((len(x), 3, 12))
    b[:, 0] = np.where(x[:, :1] > 0, E[0] + 0.5 * E[3], E[1] - E[5])
    b[:, 1] = E[2] + x[:, 1:2] * E[7] + 0.3
    ang = 1.5 * x[:, 2] + 0.5 * x[:, 3]
    b[:, 2] = np.cos(ang)[:, None] * E[0] + np.sin(ang)[:, None] * E[1] + 0.2 * E[11]
    return b


def test_recovers_piecewise_linear_rows():
    rng = np.random.default_rng(1)
    n = 30_000
    x = rng.uniform(-1, 1, (n, 4))
    dd = rng.normal(size=(n, 12))
    bt = _truth(x)
    q = np.einsum("nmj,nj->nm", bt, dd) + 0.2 + 0.01 * rng.normal(size=(n, 3))
    feats = [[0], [1], [2, 3]]
    model = fit_mapping(x, dd, q, feats, np.full(4, 0.1))
    xt = rng.uniform(-1, 1, (3000, 4))  # held out
    rows = model.predict_rows(xt)
    assert rows.shape == (3000, 3, 12)
    cos = cosine_similarity(rows, _truth(xt))
    assert np.all(np.median(cos, axis=0) > 0.99)
    single = model.predict_rows(xt[0])
    assert single.shape == (3, 12)
    np.testing.assert_allclose(single, rows[0])
    qt = model.predict_q(xt, rng.normal(size=(3000, 12)))
    assert qt.shape == (3000, 3)


def test_local_fit_exact_on_linear_data():
    import scipy.sparse as sp

    rng = np.random.default_rng(0)
    dd = rng.normal(size=(500, 12))
    b = rng.normal(size=12)
    q = dd @ b + 0.7
    f = sp.csr_matrix(rng.random((500, 3)))
    rows, bias, mass = fit_local_linear(f, dd, q, ridge=1e-10)
    np.testing.assert_allclose(rows, np.tile(b, (3, 1)), atol=1e-6)
    np.testing.assert_allclose(bias, 0.7, atol=1e-6)
