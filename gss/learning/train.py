"""Training the global self-stabilizer from transitions (docs/design.md#learned-stabilizer).

Single-joint actions get no value function: as in every Table 5 controller they are swapped in
by the joint-limit rule (Eq. 15) near a limit, and the data has them only there.

Order of work: (1) the joint motion mapping per stance and action from ⟨x, θ̈, q⟩ of the ticks
where the action was selected (there q_j = b_j·θ̈ + drift holds, Eq. 14); (2) Eq. 21 reward shares
from the learned rows; (3) feature selection per action against the observed discounted return;
(4) bases and soft-aggregation values per (action, formula). Loops run over the 35 actions and
105 functions, never over samples.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from gss.control.actions import ACTION_NAMES, JOINT, N_ACTIONS, N_LEVELS
from gss.control.targets import STANCES
from gss.data.transitions import Transitions
from gss.estimation.system_variables import GROUPS, VARIABLE_NAMES
from gss.learning.bases import BasisBank
from gss.learning.features import select_features
from gss.learning.model import GssModel, StanceMapping
from gss.learning.options import DEFAULT_GROUPS, OptionValues, option_candidates
from gss.learning.rbf_mapping import fit_action
from gss.learning.train_options import fit_options
from gss.learning.values import (
    discount,
    discounted_returns,
    fit_pairs,
    indicator_from_levels,
    reward_shares,
)

Progress = Callable[[str, int, int], None]  # (stage, done, total)
MAPPED = np.setdiff1d(np.arange(N_ACTIONS), JOINT)  # single-joint rows are e_j by definition
THETA = np.arange(GROUPS["theta"].start, GROUPS["theta"].stop)


@dataclass
class TrainConfig:
    horizon: float = 0.5  # s of look-ahead; γ = exp(−dt/horizon) (docs/design.md#value-learning)
    # Weight of joint tracking in the per-tick reward against staying up (Eq. 19 pays for not
    # moving: docs/design.md#reward-weighting): r' = 1 − w (1 − r) while standing, −100 at a
    # fall. 1 is Eq. 19.
    tracking_weight: float = 1.0
    value_features: int = 4  # ≤ 12 variables per value function (Table 7 averages 5)
    map_features: int = 3  # joint angles per mapping network
    threshold: float = 0.1  # affiliation below which a sample grows a new basis
    width: float = 1.0  # basis width per variable, as a fraction of its spread in the data
    top: int = 4  # affiliations kept per sample
    min_support: float = 0.05  # raw affiliation below which a value is not trusted
    omega: float = 0.1  # ω_C of Eq. 16 (mutual-influence penalty, in value units)
    min_rows: int = 200  # fewer selected ticks than this: no function for that pair/action
    max_bases: int = 300  # per value function, bounds the tick (docs/design.md#gaussian-bases)
    # Option values, one per Table 5 controller (gss.learning.options; `selection=options`):
    # their horizon (s), variables per value, candidate variable groups, basis width (fraction
    # of a variable's spread) and basis cap. options=False trains none.
    options: bool = True
    option_horizon: float = 6.0
    option_features: int = 3
    option_groups: tuple[str, ...] = DEFAULT_GROUPS
    option_width: float = 0.1
    option_bases: int = 1000
    seed: int = 0

    def validate(self) -> None:
        if not (
            self.horizon > 0
            and 0 <= self.tracking_weight <= 1
            and 1 <= self.value_features <= 12
            and self.map_features >= 1
            and 0 < self.threshold < 1
            and self.width > 0
            and self.top >= 1
            and self.min_rows >= 1
            and self.omega >= 0
            and self.max_bases >= 1
            and self.option_horizon > 0
            and 1 <= self.option_features <= 12
            and self.option_width > 0
            and self.option_bases >= 1
        ):
            raise ValueError(f"invalid training configuration: {self}")
        option_candidates(self.option_groups)  # names an unknown group


def variable_scale(x: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-variable basis widths (robust spread × width) and which variables vary at all."""
    lo, hi = np.percentile(x, [5, 95], axis=0)
    spread = (hi - lo) / 3.29  # ≈ σ for a normal variable
    varies = spread > 1e-9
    return np.where(varies, spread * width, 1.0), varies


def _mapping_features(x: np.ndarray, dd: np.ndarray, q: np.ndarray, k: int, rng) -> list[int]:
    """Joint angles that best explain what one global linear map q ≈ b·θ̈ + v leaves over."""
    u = np.hstack([dd, np.ones((len(dd), 1))])
    w, *_ = np.linalg.lstsq(u, q, rcond=None)
    resid = q - u @ w
    sel = select_features(x, resid, k=k, candidates=THETA, rng=rng, min_score=-np.inf)
    return sel.indices


def fit_mappings(
    tr: Transitions, scale: np.ndarray, cfg: TrainConfig, progress: Progress | None = None
) -> tuple[dict[int, StanceMapping], dict[int, dict[int, list[int]]], np.ndarray]:
    """One RBF network per (stance, non-joint action) that was selected often enough.

    Also returns every transition's learned rows of its *selected* actions (n, 35, 12; the
    others 0; single-joint rows e_j): Eq. 21 needs no more, and only those rows have data.
    """
    rng = np.random.default_rng(cfg.seed)
    codes = [int(c) for c in np.unique(tr.stance)]
    out: dict[int, StanceMapping] = {}
    feats: dict[int, dict[int, list[int]]] = {}
    total, done = len(codes) * len(MAPPED), 0
    b_sel = np.zeros((len(tr), N_ACTIONS, 12), dtype=np.float32)
    b_sel[:, JOINT, JOINT] = 1.0
    for code in codes:  # ≤ 4 stances × 23 actions
        acts, groups, rows_l, bias_l = [], [], [], []
        feats[code] = {}
        for j in MAPPED:
            done += 1
            if progress:
                progress("mapping", done, total)
            rows = np.flatnonzero((tr.stance == code) & (tr.active[:, j] > 0))
            if len(rows) < cfg.min_rows:
                continue
            x, dd, q = tr.x[rows], tr.ddtheta[rows], tr.q[rows, j]
            f = _mapping_features(x, dd, q, cfg.map_features, rng)
            am = fit_action(x, dd, q, f, scale[f], cfg.threshold, cfg.top)
            b_sel[rows, j] = am.bases.normalized(x[:, am.features], cfg.top) @ am.rows
            acts.append(int(j))
            groups.append((am.features, am.bases))
            rows_l.append(am.rows)
            bias_l.append(am.bias)
            feats[code][int(j)] = [int(i) for i in f]
        if acts:
            out[code] = StanceMapping(
                np.array(acts),
                BasisBank(groups, len(VARIABLE_NAMES)),
                np.concatenate(rows_l),
                np.concatenate(bias_l),
            )
    return out, feats, b_sel


def weighted_reward(reward: np.ndarray, terminal: np.ndarray, weight: float) -> np.ndarray:
    """r' = 1 − w (1 − r) for a tick standing, the failure reward unchanged (TrainConfig)."""
    r = np.asarray(reward, dtype=float)
    return np.where(np.asarray(terminal, dtype=bool), r, 1.0 - weight * (1.0 - r))


def reward_shares_batched(
    b: np.ndarray, tr: Transitions, ind: np.ndarray, chunk: int = 20_000
) -> np.ndarray:
    """Eq. 21 shares (n, 35, 3) from the learned rows b (n, 35, 12), chunk by chunk."""
    out = np.zeros(ind.shape, dtype=np.float32)
    for a in range(0, len(tr), chunk):
        sl = slice(a, a + chunk)
        out[sl] = reward_shares(b[sl].astype(float), tr.ddtheta[sl], ind[sl])
    return out


def option_values_for(
    tr: Transitions, reward: np.ndarray, cfg: TrainConfig, rng: np.random.Generator
) -> tuple[OptionValues | None, dict[str, list[int]]]:
    """The controllers' option values with the configuration's settings (fit_options)."""
    return fit_options(
        tr,
        reward,
        variable_scale(tr.x, cfg.option_width)[0],
        cfg.option_horizon,
        cfg.option_features,
        option_candidates(cfg.option_groups),
        cfg.threshold,
        cfg.top,
        cfg.option_bases,
        cfg.min_rows,
        rng,
    )


def train(
    tr: Transitions, cfg: TrainConfig | None = None, progress: Progress | None = None
) -> GssModel:
    """The whole pipeline from transitions to a model (see the module docstring)."""
    cfg = cfg or TrainConfig()
    cfg.validate()
    if len(tr) == 0:
        raise ValueError("no transitions to train on")
    t0 = time.perf_counter()
    scale, varies = variable_scale(tr.x, cfg.width)
    mappings, map_feats, b_sel = fit_mappings(tr, scale, cfg, progress)
    if not mappings:
        raise ValueError("no action was selected often enough to learn a joint mapping")
    t1 = time.perf_counter()
    ind = indicator_from_levels(tr.active, tr.level, N_LEVELS)
    shares = reward_shares_batched(b_sel, tr, ind)
    del b_sel
    gamma = discount(cfg.horizon)
    reward = weighted_reward(tr.reward, tr.terminal, cfg.tracking_weight)
    ret = discounted_returns(reward, tr.episode, gamma)
    rng = np.random.default_rng(cfg.seed)
    cand = np.flatnonzero(varies)
    features: list[list[int]] = []
    for j in range(N_ACTIONS):  # per action: shared by its three formulas (Table 7)
        rows = np.flatnonzero(tr.active[:, j] > 0)
        if j in JOINT or len(rows) < cfg.min_rows:
            features.append([int(cand[0])])
            continue
        sel = select_features(tr.x[rows], ret[rows], k=cfg.value_features, candidates=cand, rng=rng)
        features.append(sel.indices or [int(cand[np.argmax(sel.relevance[cand])])])
        if progress:
            progress("features", j + 1, N_ACTIONS)
    t2 = time.perf_counter()
    keep = ind.sum(axis=0) >= cfg.min_rows  # (35, 3): pairs with enough data
    keep[JOINT] = False  # single-joint actions enter by the joint-limit rule (Eq. 15) only
    pv = fit_pairs(
        tr.x,
        tr.x_next,
        reward,
        tr.terminal,
        ind * keep[None],
        shares.astype(float),
        features,
        scale,
        gamma,
        cfg.threshold,
        cfg.top,
        cfg.max_bases,
        rng,
    )
    t3 = time.perf_counter()
    options, option_features = (
        option_values_for(tr, reward, cfg, rng) if cfg.options else (None, {})
    )
    t4 = time.perf_counter()
    pairs, groups, qs, masses, iters = [], [], [], [], []
    for j in range(N_ACTIONS):
        for k in range(N_LEVELS):
            p = pv[j][k]
            if p is None or len(p.bases) == 0:
                continue
            pairs.append((j, k))
            groups.append((p.features, p.bases))
            qs.append(p.q)
            masses.append(p.mass)
            iters.append((p.iterations, p.converged))
    if not pairs:
        raise ValueError("no (action, formula) pair had enough data for a value function")
    meta = {
        "config": asdict(cfg),
        "gamma": gamma,
        "omega": cfg.omega,
        "min_support": cfg.min_support,
        "transitions": len(tr),
        "episodes": tr.n_episodes,
        "value_features": {
            ACTION_NAMES[j]: [VARIABLE_NAMES[i] for i in features[j]] for j in range(N_ACTIONS)
        },
        "value_bases": {
            f"{ACTION_NAMES[j]}@{k + 1}": len(g[1]) for (j, k), g in zip(pairs, groups, strict=True)
        },
        "mapping_features": {
            "/".join(STANCES[c]): {
                ACTION_NAMES[j]: [VARIABLE_NAMES[i] for i in f] for j, f in fs.items()
            }
            for c, fs in map_feats.items()
        },
        "converged": int(sum(ok for _, ok in iters)),
        "max_iterations": int(max(it for it, _ in iters)),
        "seconds": {
            "mapping": round(t1 - t0, 2),
            "features": round(t2 - t1, 2),
            "values": round(t3 - t2, 2),
            "options": round(t4 - t3, 2),
        },
        "option_features": {c: [VARIABLE_NAMES[i] for i in f] for c, f in option_features.items()},
    }
    return GssModel(
        np.array(pairs, dtype=np.int64),
        BasisBank(groups, len(VARIABLE_NAMES)),
        np.concatenate(qs),
        np.concatenate(masses),
        mappings,
        meta,
        options,
    )


def table7(model: GssModel) -> str:
    """The variables chosen per action (its formulas' value functions share them), with basis
    counts per formula level (Table 7 style)."""
    from gss.learning.features import report

    names = list(VARIABLE_NAMES)
    vf = model.meta.get("value_features", {})
    nb = model.meta.get("value_bases", {})
    sel = {
        a: [names.index(v) for v in vs]
        for a, vs in vf.items()
        if any(f"{a}@{k}" in nb for k in (1, 2, 3))
    }
    counts = {a: [nb.get(f"{a}@{k}", 0) for k in (1, 2, 3)] for a in sel}
    return report(sel, names, counts, rows="actions with value functions")
