"""Gaussian bases of a state space (Eq. 10–11), grown from data (docs/design.md#gaussian-bases).

A sample whose best raw affiliation f(s, ψ) = exp(−½ (μ−s)ᵀ Σ⁻¹ (μ−s)) is below `threshold`
starts a new basis (diagonal covariance from `scale`); otherwise it refines the winner's mean and
covariance with a running (Chan) update. Data are processed in mini-batches so every step is a
handful of array operations: candidates come from a cKDTree over the scale-whitened means and the
exact Mahalanobis affiliation is computed only for the k nearest.

Refined covariances are kept within [clip_lo², clip_hi²] × the initial one (in whitened axes):
a basis that sees a thin trajectory must not collapse into a needle, and the bound is what makes
the KD-tree candidates (nearest in whitened Euclidean distance) the right ones to check.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


def _precision_cholesky(cov: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = Σ⁻¹ for a stack (n, d, d), so the Mahalanobis term is ‖(s−μ) L‖²."""
    return np.linalg.cholesky(np.linalg.inv(cov))


class GaussianBases:
    """A growing set of Gaussian basis functions over a d-dimensional state s."""

    def __init__(
        self,
        scale: np.ndarray,
        threshold: float = 0.3,
        max_bases: int = 50_000,
        prior_weight: float = 10.0,
        clip: tuple[float, float] = (0.5, 2.0),
        candidates: int = 8,
        spawn_margin: float = 0.5,
    ) -> None:
        self.scale = np.asarray(scale, dtype=float).ravel()
        if np.any(self.scale <= 0):
            raise ValueError("scale must be positive")
        if not 0.0 < threshold < 1.0:
            raise ValueError("threshold must be in (0, 1)")
        self.dim = self.scale.size
        self.threshold = float(threshold)
        self.max_bases = int(max_bases)
        self.prior_weight = float(prior_weight)
        self.clip = (float(clip[0]), float(clip[1]))
        self.candidates = int(candidates)
        # whitened radius at which a fresh basis' affiliation equals the threshold
        self.radius = float(np.sqrt(-2.0 * np.log(self.threshold)))
        # new bases are packed tighter than the threshold radius so that the drift of a mean
        # under refinement does not uncover the samples that spawned it (growth then stops on
        # repeated data instead of creeping)
        self.spawn_radius = self.radius * float(spawn_margin)
        d = self.dim
        self.means = np.empty((0, d))
        self.cov = np.empty((0, d, d))
        self.prec_chol = np.empty((0, d, d))
        self.counts = np.empty(0)
        self._m2 = np.empty((0, d, d))
        self._tree: cKDTree | None = None

    # ------------------------------------------------------------------ state
    @property
    def n_bases(self) -> int:
        return self.means.shape[0]

    def __len__(self) -> int:
        return self.n_bases

    def _rebuild_tree(self) -> None:
        self._tree = cKDTree(self.means / self.scale) if self.n_bases else None

    @classmethod
    def from_arrays(
        cls,
        means: np.ndarray,
        cov: np.ndarray,
        counts: np.ndarray,
        scale: np.ndarray,
        **kw: Any,
    ) -> GaussianBases:
        """Rebuild from stored arrays (model file); refinement continues from the counts."""
        self = cls(scale, **kw)
        self.means = np.array(means, dtype=float)
        self.cov = np.array(cov, dtype=float)
        self.counts = np.array(counts, dtype=float)
        n = np.maximum(self.counts, 0.0)
        prior = np.diag(self.scale**2)
        # invert cov = (c0 Σ0 + κ M2) / (c0 + n) (before clipping) as well as we can
        kappa = self._kappa()
        self._m2 = (self.prior_weight + n)[:, None, None] * self.cov - self.prior_weight * prior
        self._m2 /= kappa
        self.prec_chol = _precision_cholesky(self.cov) if len(self.means) else self.prec_chol
        self._rebuild_tree()
        return self

    def _kappa(self) -> float:
        # samples accepted by a basis lie inside its threshold ellipsoid; for locally uniform
        # data their covariance is r²/(d+2) of the basis', so scale scatter back up by (d+2)/r²
        return (self.dim + 2) / self.radius**2

    # ------------------------------------------------------------------ affiliation
    def _candidates(self, s: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(n, k) indices of the k nearest means and the exact raw affiliations to them."""
        assert self._tree is not None
        k = min(k, self.n_bases)
        _, idx = self._tree.query(s / self.scale, k=k)
        idx = idx.reshape(len(s), k)
        out = np.empty(idx.shape)
        step = max(1, 200_000 // (k * self.dim * self.dim))
        for a in range(0, len(s), step):  # chunks bound memory of the (n, k, d, d) gather
            b = a + step
            diff = s[a:b, None, :] - self.means[idx[a:b]]
            y = np.einsum("nkd,nkde->nke", diff, self.prec_chol[idx[a:b]])
            out[a:b] = np.exp(-0.5 * np.einsum("nke,nke->nk", y, y))
        return idx, out

    def best(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Best raw affiliation (n,) and its basis index (n,) for each sample."""
        s = np.atleast_2d(np.asarray(s, dtype=float))
        if self.n_bases == 0:
            return np.zeros(len(s)), np.full(len(s), -1)
        idx, f = self._candidates(s, self.candidates)
        j = np.argmax(f, axis=1)
        rows = np.arange(len(s))
        return f[rows, j], idx[rows, j]

    def affiliations(self, s: np.ndarray, top: int = 4, min_value: float = 1e-12) -> sp.csr_matrix:
        """Raw affiliations f (Eq. 10), the `top` largest per row, as an (n, n_bases) CSR matrix."""
        s = np.atleast_2d(np.asarray(s, dtype=float))
        n = len(s)
        if self.n_bases == 0:
            return sp.csr_matrix((n, 0))
        top = min(top, self.n_bases)
        idx, f = self._candidates(s, max(top, self.candidates))
        if f.shape[1] > top:
            part = np.argpartition(-f, top - 1, axis=1)[:, :top]
            idx = np.take_along_axis(idx, part, axis=1)
            f = np.take_along_axis(f, part, axis=1)
        f = np.where(f >= min_value, f, 0.0)
        m = sp.csr_matrix(
            (f.ravel(), idx.ravel(), np.arange(0, n * top + 1, top)), shape=(n, self.n_bases)
        )
        m.eliminate_zeros()
        m.sort_indices()
        return m

    def normalized(self, s: np.ndarray, top: int = 4) -> sp.csr_matrix:
        """Normalised affiliations f̂ (Eq. 11) over the kept top entries; rows sum to 1.

        Rows with no affiliation at all stay empty (sum 0): use `supported` to mask them.
        """
        return normalize_rows(self.affiliations(s, top))

    def supported(self, s: np.ndarray, min_affiliation: float = 0.05) -> np.ndarray:
        """True where the best raw affiliation reaches `min_affiliation` (off-policy support)."""
        return self.best(s)[0] >= min_affiliation

    # ------------------------------------------------------------------ growth
    def fit(self, s: np.ndarray, batch_size: int = 4096, epochs: int = 1) -> GaussianBases:
        """Grow/refine over the data `epochs` times in mini-batches; returns self."""
        s = np.atleast_2d(np.asarray(s, dtype=float))
        if s.shape[1] != self.dim:
            raise ValueError(f"expected {self.dim} features, got {s.shape[1]}")
        for _ in range(epochs):
            for a in range(0, len(s), batch_size):
                self._grow_batch(s[a : a + batch_size])
        return self

    def _add(self, centres: np.ndarray) -> np.ndarray:
        room = self.max_bases - self.n_bases
        centres = centres[:room]
        n0, d = self.n_bases, self.dim
        k = len(centres)
        self.means = np.concatenate([self.means, centres])
        prior = np.broadcast_to(np.diag(self.scale**2), (k, d, d))
        self.cov = np.concatenate([self.cov, prior])
        self.prec_chol = np.concatenate([self.prec_chol, _precision_cholesky(prior.copy())])
        self.counts = np.concatenate([self.counts, np.zeros(k)])
        self._m2 = np.concatenate([self._m2, np.zeros((k, d, d))])
        self._rebuild_tree()
        return np.arange(n0, n0 + k)

    def _spawn(self, pending: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Create bases covering `pending` samples; returns (sample rows, new basis index).

        One centre per occupied whitened grid cell (side = radius) per round, then the samples
        still outside every new basis' threshold go round again: a few vectorised rounds
        instead of one new basis per Python iteration.
        """
        rows_all = np.arange(len(pending))
        assigned = np.full(len(pending), -1)
        todo = rows_all
        new_ids: list[np.ndarray] = []
        new_centres: list[np.ndarray] = []
        for _ in range(16):
            if len(todo) == 0 or self.n_bases >= self.max_bases:
                break
            w = pending[todo] / self.scale
            cells = np.floor(w / self.spawn_radius).astype(np.int64)
            _, first = np.unique(cells, axis=0, return_index=True)
            ids = self._add(pending[todo[np.sort(first)]])
            if len(ids) == 0:
                break
            new_ids.append(ids)
            new_centres.append(self.means[ids] / self.scale)
            tree = cKDTree(np.concatenate(new_centres))
            dist, near = tree.query(w, k=1)
            inside = dist <= self.spawn_radius
            assigned[todo[inside]] = np.concatenate(new_ids)[near[inside]]
            todo = todo[~inside]
        if len(todo) and new_ids:  # cap reached: give the rest to the nearest new basis
            tree = cKDTree(np.concatenate(new_centres))
            _, near = tree.query(pending[todo] / self.scale, k=1)
            assigned[todo] = np.concatenate(new_ids)[near]
        ok = assigned >= 0
        return rows_all[ok], assigned[ok]

    def _grow_batch(self, s: np.ndarray) -> None:
        best, win = self.best(s)
        uncovered = best < self.threshold
        if self.n_bases >= self.max_bases:
            uncovered[:] = False  # no room: everything refines its nearest basis
        rows = np.flatnonzero(~uncovered)
        winners = win[rows]
        if uncovered.any():
            unc = np.flatnonzero(uncovered)
            r_new, w_new = self._spawn(s[unc])
            rows = np.concatenate([rows, unc[r_new]])
            winners = np.concatenate([winners, w_new])
        keep = winners >= 0
        self._refine(s[rows[keep]], winners[keep])

    def _refine(self, s: np.ndarray, winners: np.ndarray) -> None:
        """Chan's parallel mean/scatter update of each winner with its batch samples."""
        if len(s) == 0:
            return
        ids, inv = np.unique(winners, return_inverse=True)
        d = self.dim
        diff = s - self.means[winners]  # centred on the current mean for accuracy
        nb = np.bincount(inv, minlength=len(ids)).astype(float)
        onehot = sp.csr_matrix((np.ones(len(s)), (inv, np.arange(len(s)))), (len(ids), len(s)))
        delta = (onehot @ diff) / nb[:, None]
        outer = (onehot @ (diff[:, :, None] * diff[:, None, :]).reshape(len(s), d * d)).reshape(
            len(ids), d, d
        )
        m2_b = outer - nb[:, None, None] * delta[:, :, None] * delta[:, None, :]
        na = self.counts[ids]
        n = na + nb
        corr = (na * nb / n)[:, None, None] * delta[:, :, None] * delta[:, None, :]
        self._m2[ids] += m2_b + corr
        self.means[ids] += delta * (nb / n)[:, None]
        self.counts[ids] = n
        prior = np.diag(self.scale**2)
        c0 = self.prior_weight
        cov = (c0 * prior + self._kappa() * self._m2[ids]) / (c0 + n)[:, None, None]
        # clip eigenvalues in whitened axes to [lo², hi²]
        inv_s = 1.0 / self.scale
        cw = cov * inv_s[None, :, None] * inv_s[None, None, :]
        evals, evecs = np.linalg.eigh(cw)
        evals = np.clip(evals, self.clip[0] ** 2, self.clip[1] ** 2)
        cw = np.einsum("nij,nj,nkj->nik", evecs, evals, evecs)
        self.cov[ids] = cw * self.scale[None, :, None] * self.scale[None, None, :]
        self.prec_chol[ids] = _precision_cholesky(self.cov[ids])
        self._rebuild_tree()


def normalize_rows(m: sp.csr_matrix) -> sp.csr_matrix:
    """Divide each CSR row by its sum (Eq. 11); empty rows stay empty."""
    sums = np.asarray(m.sum(axis=1)).ravel()
    inv = np.divide(1.0, sums, out=np.zeros_like(sums), where=sums > 0)
    return sp.csr_matrix(sp.diags(inv) @ m)


SKIP_D2 = 18.4  # squared Mahalanobis distance beyond which a basis' affiliation (< 1e-4) is 0


class BasisBank:
    """Several functions' bases packed into one padded array for the per-tick fast path.

    One tick needs raw affiliations of one x against every basis of 105 value functions and 35
    mapping networks; doing that per function costs ~140 small numpy calls. Packed, it is a few
    vectorised operations over all bases (brute force, so the normalisation of Eq. 11 is over
    all of a function's bases, not a top-k). Group g owns rows offsets[g]:offsets[g+1].
    """

    def __init__(self, groups: Sequence[tuple[Sequence[int], GaussianBases]], n_vars: int) -> None:
        if not groups:
            raise ValueError("BasisBank needs at least one group")
        dmax = max(len(f) for f, _ in groups)
        sizes = np.array([len(b) for _, b in groups])
        if np.any(sizes == 0):
            raise ValueError("every group needs at least one basis")
        total = int(sizes.sum())
        self.offsets = np.concatenate([[0], np.cumsum(sizes)])
        self.n_vars = n_vars
        self.gather = np.full((total, dmax), n_vars)  # index n_vars → the appended 0
        self.means = np.zeros((total, dmax))
        self.prec_chol = np.zeros((total, dmax, dmax))
        for g, (feat, bases) in enumerate(groups):  # build time only: one pass per function
            a, b, d = self.offsets[g], self.offsets[g + 1], len(feat)
            self.gather[a:b, :d] = np.asarray(feat)
            self.means[a:b, :d] = bases.means
            self.prec_chol[a:b, :d, :d] = bases.prec_chol
        self.starts = self.offsets[:-1]

    @classmethod
    def from_arrays(
        cls,
        gather: np.ndarray,
        means: np.ndarray,
        prec_chol: np.ndarray,
        offsets: np.ndarray,
        n_vars: int,
    ) -> BasisBank:
        """Rebuild a packed bank from `to_arrays()` (the model file); no training code needed."""
        self = cls.__new__(cls)
        self.gather = np.asarray(gather, dtype=np.int64)
        self.means = np.asarray(means, dtype=float)
        self.prec_chol = np.asarray(prec_chol, dtype=float)
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.n_vars = int(n_vars)
        total = int(self.offsets[-1])
        if (
            self.gather.shape[0] != total
            or self.means.shape != self.gather.shape
            or self.prec_chol.shape != (*self.gather.shape, self.gather.shape[1])
            or np.any(np.diff(self.offsets) <= 0)
            or self.gather.min(initial=0) < 0
            or self.gather.max(initial=0) > self.n_vars
            or np.any(
                self.gather != np.repeat(self.gather[self.offsets[:-1]], np.diff(self.offsets), 0)
            )
        ):
            raise ValueError("inconsistent basis bank arrays")
        self.starts = self.offsets[:-1]
        return self

    def subset(self, groups: Sequence[int]) -> BasisBank:
        """A bank of only these groups (in this order), for a tick that needs a few functions.

        Each basis' affiliation and each group's sums are the same arithmetic in the same order
        as in the whole bank, so the values it gives are bit for bit the whole bank's."""
        groups = np.asarray(groups, dtype=np.int64)
        rows = self.rows(groups)
        sizes = np.diff(self.offsets)[groups]
        return BasisBank.from_arrays(
            self.gather[rows],
            self.means[rows],
            self.prec_chol[rows],
            np.concatenate([[0], np.cumsum(sizes)]),
            self.n_vars,
        )

    def rows(self, groups: Sequence[int]) -> np.ndarray:
        """The basis rows of these groups, group after group (per-basis arrays of a subset)."""
        return np.concatenate([np.arange(self.offsets[g], self.offsets[g + 1]) for g in groups])

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "gather": self.gather,
            "means": self.means,
            "prec_chol": self.prec_chol,
            "offsets": self.offsets,
        }

    @property
    def n_groups(self) -> int:
        return len(self.starts)

    @property
    def sizes(self) -> np.ndarray:
        return np.diff(self.offsets)

    def _prepare(self) -> None:
        # Dimension-major float32 copies and preallocated buffers: one tick is then a few dozen
        # whole-array operations over all bases (a Python loop over the ≤ d² entries of the
        # factor, never over bases); float32 halves the memory traffic and costs < 1e-6 in an
        # affiliation. A group's bases share its features, so x is gathered per group (G × d)
        # and repeated over the group's bases rather than indexed per basis.
        d, total = self.gather.shape[1], int(self.offsets[-1])
        self._group_feat_t = np.ascontiguousarray(self.gather[self.starts].T)  # (d, G)
        self._means_t = np.ascontiguousarray(self.means.T, dtype=np.float32)
        chol = self.prec_chol
        terms: dict[int, list[tuple[int, np.ndarray]]] = {}
        for j in range(d):  # y_j = Σ_i diff_i L_ij over the non-zero entries of the factor
            for i in range(d):
                if np.any(chol[:, i, j] != 0.0):
                    c = np.ascontiguousarray(chol[:, i, j], dtype=np.float32)
                    terms.setdefault(j, []).append((i, c))
        self._terms = terms
        self._xe = np.zeros(self.n_vars + 1, dtype=np.float32)
        self._diff = np.empty((d, total), dtype=np.float32)
        self._y = np.empty(total, dtype=np.float32)
        self._tmp = np.empty(total, dtype=np.float32)
        self._d2 = np.empty(total, dtype=np.float32)
        self._sizes = np.diff(self.offsets)

    def raw(self, x: np.ndarray) -> np.ndarray:
        """Raw affiliations (total_bases,) of one system-variable vector x (Eq. 10).

        exp(−d²/2) with d² the Mahalanobis distance to each basis; beyond d² = SKIP_D2
        (affiliation < 1e-4) it is 0, so far bases carry no weight.
        """
        if not hasattr(self, "_terms"):
            self._prepare()
        xe = self._xe
        xe[:-1] = x  # float32; padded dims read the trailing 0
        diff, y, tmp, d2 = self._diff, self._y, self._tmp, self._d2
        xg = xe[self._group_feat_t]  # (d, G)
        np.subtract(np.repeat(xg, self._sizes, axis=1), self._means_t, out=diff)
        d2.fill(0.0)
        for terms in self._terms.values():
            (i0, c0), rest = terms[0], terms[1:]
            np.multiply(diff[i0], c0, out=y)
            for i, c in rest:
                np.multiply(diff[i], c, out=tmp)
                y += tmp
            np.multiply(y, y, out=tmp)
            d2 += tmp
        # Most bases are far from any one x (about three in four here): exp only the near ones.
        near = np.flatnonzero(d2 <= SKIP_D2)
        out = np.zeros(len(d2))
        out[near] = np.exp(d2[near] * np.float32(-0.5))
        return out

    def group_sum(self, v: np.ndarray) -> np.ndarray:
        """Σ over each group's rows of v (total,) or (total, k)."""
        return np.add.reduceat(v, self.starts, axis=0)

    def group_max(self, v: np.ndarray) -> np.ndarray:
        return np.maximum.reduceat(v, self.starts, axis=0)

    def mean_at(self, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per group at x: the affiliation-weighted mean of the per-basis q (Eq. 11) and the
        largest raw affiliation (how near the data that trained it x is)."""
        f = self.raw(x)
        tot = self.group_sum(f)
        return self.group_sum(f * q) / np.maximum(tot, 1e-300), self.group_max(f)
