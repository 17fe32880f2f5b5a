"""Fitting the option values of gss.learning.options (docs/design.md#option-values)."""

from __future__ import annotations

import numpy as np

from gss.catalog import CONTROLLER_NAMES
from gss.data.transitions import Transitions
from gss.learning.bases import BasisBank, GaussianBases
from gss.learning.features import select_features
from gss.learning.options import N_CONTROLLERS, OptionValues, controller_labels
from gss.learning.values import discount, discounted_returns, learn_values


def fit_options(
    tr: Transitions,
    reward: np.ndarray,
    scale: np.ndarray,
    horizon: float,
    n_features: int,
    candidates: np.ndarray,
    threshold: float,
    top: int,
    max_bases: int,
    min_rows: int,
    rng: np.random.Generator,
) -> tuple[OptionValues | None, dict[str, list[int]]]:
    """One value per controller with at least `min_rows` ticks (a loop over ≤ 18 controllers).

    reward: the per-tick reward the action values use (weighted Eq. 19, −100 at a fall);
    scale: per-variable basis widths; candidates: the variables mRMR may choose from. Returns
    the values (None if no controller had data) and the chosen variables per controller."""
    gamma = discount(horizon)
    labels = controller_labels(tr.active, tr.level)
    ret = discounted_returns(reward, tr.episode, gamma)
    varies = candidates[np.ptp(tr.x[:, candidates], axis=0) > 0]
    controllers, groups, qs, masses = [], [], [], []
    chosen: dict[str, list[int]] = {}
    for c in range(N_CONTROLLERS):
        rows = np.flatnonzero(labels == c)
        if len(rows) < min_rows or not varies.size:
            continue
        # always n_features: the regime is in the platform's pose as a whole (measured, the
        # stopping rule left one variable, and the value then saw one axis of the shaking)
        sel = select_features(
            tr.x[rows], ret[rows], k=n_features, candidates=varies, rng=rng, min_score=-np.inf
        )
        feat = np.array(sel.indices or [int(varies[np.argmax(sel.relevance[varies])])])
        s = tr.x[rows][:, feat]
        bases = GaussianBases(scale[feat], threshold=threshold, max_bases=max_bases)
        bases.fit(s[rng.permutation(len(s))])
        q, mass, _, _ = learn_values(
            s, tr.x_next[rows][:, feat], reward[rows], tr.terminal[rows], bases, gamma, top=top
        )
        controllers.append(c)
        groups.append((feat, bases))
        qs.append(q)
        masses.append(mass)
        chosen[CONTROLLER_NAMES[c]] = [int(i) for i in feat]
    if not controllers:
        return None, chosen
    bank = BasisBank(groups, tr.x.shape[1])
    q, mass = np.concatenate(qs), np.concatenate(masses)
    return OptionValues(np.array(controllers), bank, q, mass, gamma), chosen
