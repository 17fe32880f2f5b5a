"""Joint motion mapping B(x) from ⟨x, q, θ̈⟩ data: one RBF network per action (Eq. 22–30).

Per basis ψ_ij of action i a weighted least-squares fit (Eq. 25–27) of q_i ≈ b_Rij·θ̈ + v_ij with
weights f(s, ψ_ij) and a small ridge; b_i(x) = B_iᵀ f̂_i(x) (Eq. 24). The normal equations of all
bases are accumulated at once as sparse Fᵀ @ [u⊗u] products (u = [θ̈, 1]) and solved as one
batched `np.linalg.solve`, so there is no loop over bases or samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gss.learning.bases import GaussianBases

N_JOINTS = 12


@dataclass
class ActionMap:
    """One action's network: bases over its features, per-basis rows B (nb, 12) and biases v."""

    features: np.ndarray
    bases: GaussianBases
    rows: np.ndarray  # (nb, 12) b_Rij
    bias: np.ndarray  # (nb,) v_ij
    mass: np.ndarray  # (nb,) Σ f: how much data each local fit saw


def fit_local_linear(
    f: sp.spmatrix, ddtheta: np.ndarray, q: np.ndarray, ridge: float = 1e-6, chunk: int = 50_000
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve Eq. 27 for every basis: [b_Rij v_ij]ᵀ = (Û Uᵀ + λI)⁻¹ Û q_L.

    f: (n, nb) sparse raw affiliations (Eq. 25 weights); ddtheta (n, 12); q (n,).
    The ridge λ_j = ridge·tr(ÛUᵀ)/13 is relative so it is unit-free; bases with no data get 0.
    """
    n, p = ddtheta.shape[0], ddtheta.shape[1] + 1
    nb = f.shape[1]
    g = np.zeros((nb, p * p))
    h = np.zeros((nb, p))
    ft = f.T.tocsr()
    for a in range(0, n, chunk):  # bounds the (chunk, 169) outer-product block
        u = np.hstack([ddtheta[a : a + chunk], np.ones((min(chunk, n - a), 1))])
        fa = ft[:, a : a + chunk]
        g += fa @ (u[:, :, None] * u[:, None, :]).reshape(len(u), p * p)
        h += fa @ (u * q[a : a + chunk, None])
    g = g.reshape(nb, p, p)
    lam = ridge * np.trace(g, axis1=1, axis2=2) / p + 1e-12
    g += lam[:, None, None] * np.eye(p)
    w = np.linalg.solve(g, h[:, :, None])[:, :, 0]
    mass = np.asarray(f.sum(axis=0)).ravel()
    return w[:, :-1], w[:, -1], mass


def fit_action(
    x: np.ndarray,
    ddtheta: np.ndarray,
    q: np.ndarray,
    features: Sequence[int],
    scale: np.ndarray,
    threshold: float = 0.3,
    top: int = 4,
    ridge: float = 1e-6,
) -> ActionMap:
    """Grow bases over s = x[:, features] (scale: per-feature widths) and fit the local rows."""
    feat = np.asarray(features, dtype=int)
    s = x[:, feat]
    bases = GaussianBases(np.asarray(scale, dtype=float), threshold=threshold).fit(s)
    rows, bias, mass = fit_local_linear(bases.affiliations(s, top), ddtheta, q, ridge)
    return ActionMap(feat, bases, rows, bias, mass)


class JointMapping:
    """The RBF networks of all actions; `predict_rows` gives B(x) (Eq. 24)."""

    def __init__(self, maps: Sequence[ActionMap], top: int = 4) -> None:
        self.maps = list(maps)
        self.top = top

    @property
    def n_actions(self) -> int:
        return len(self.maps)

    def predict_rows(self, x: np.ndarray) -> np.ndarray:
        """b_i(x) = B_iᵀ f̂_i(x) for every action: (n_actions, 12) for x (113,), else (n, m, 12)."""
        x = np.asarray(x, dtype=float)
        xs = np.atleast_2d(x)
        out = np.empty((len(xs), self.n_actions, N_JOINTS))
        for i, m in enumerate(self.maps):  # per action (35), vectorised over samples
            out[:, i] = m.bases.normalized(xs[:, m.features], self.top) @ m.rows
        return out[0] if x.ndim == 1 else out

    def predict_q(self, x: np.ndarray, ddtheta: np.ndarray) -> np.ndarray:
        """q_i = f̂_iᵀ (B_i θ̈ + v_i) (Eq. 23) for a batch: (n, n_actions)."""
        xs = np.atleast_2d(x)
        dd = np.atleast_2d(ddtheta)
        out = np.empty((len(xs), self.n_actions))
        for i, m in enumerate(self.maps):
            f = m.bases.normalized(xs[:, m.features], self.top)
            out[:, i] = np.einsum("nj,nj->n", f @ m.rows, dd) + f @ m.bias
        return out


def fit_mapping(
    x: np.ndarray,
    ddtheta: np.ndarray,
    q: np.ndarray,
    features: Sequence[Sequence[int]],
    scale: np.ndarray,
    threshold: float = 0.3,
    top: int = 4,
    ridge: float = 1e-6,
) -> JointMapping:
    """Fit every action's network: q (n, m), features[i] for action i, scale (n_vars,)."""
    maps = [
        fit_action(x, ddtheta, q[:, i], f, scale[np.asarray(f, dtype=int)], threshold, top, ridge)
        for i, f in enumerate(features)
    ]
    return JointMapping(maps, top)


def cosine_similarity(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Signed cosine between predicted and reference rows along the last axis (sign matters)."""
    num = np.einsum("...j,...j->...", pred, ref)
    den = np.linalg.norm(pred, axis=-1) * np.linalg.norm(ref, axis=-1)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)
