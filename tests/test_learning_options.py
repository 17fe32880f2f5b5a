"""Option values, one per Table 5 controller: labels, the values of a known chain, a switch rule
recovered from data where it is known, the stabilizer's choice by them
(docs/design.md#option-values)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from gss.catalog import CONTROLLER_NAMES, FAMILIES
from gss.control.actions import JOINT, N_ACTIONS
from gss.control.controllers import selection
from gss.data.transitions import Transitions
from gss.estimation.system_variables import GROUPS, VARIABLE_NAMES
from gss.learning.options import controller_labels, option_candidates
from gss.learning.train import TrainConfig, option_values_for

PZ, PX = VARIABLE_NAMES.index("platform.z"), VARIABLE_NAMES.index("platform.x")


def _ran(name: str, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(n, 35) active and level rows of `n` ticks of one Table 5 controller."""
    fam, lv = name[:2], int(name[2])
    active = np.zeros((n, N_ACTIONS), np.int8)
    active[:, selection(fam)] = 1
    return active, active * lv


def test_every_table_5_controller_is_recognised_from_its_active_rows():
    for i, name in enumerate(CONTROLLER_NAMES):
        assert controller_labels(*_ran(name)) == [i]
    # the joint-limit rule swaps a single-joint row in for one of the selection: still TE2
    active, level = _ran("TE2")
    swap = selection("TE")[-1]
    active[0, swap], level[0, swap] = 0, 0
    active[0, JOINT[0]], level[0, JOINT[0]] = 1, 2
    assert controller_labels(active, level) == [CONTROLLER_NAMES.index("TE2")]
    mixed = level.copy()
    mixed[0, selection("TE")[0]] = 3  # formulas at two levels: no Table 5 controller
    assert controller_labels(active, mixed) == [-1]
    tc, _ = _ran("TC1")
    te, _ = _ran("TE1")
    both = tc | te  # rows of two selections at once
    assert controller_labels(both, both) == [-1]
    assert controller_labels(np.zeros((1, N_ACTIONS)), np.zeros((1, N_ACTIONS))) == [-1]


def test_candidate_groups_are_system_variable_groups():
    idx = option_candidates(("platform", "dplatform"))
    assert [VARIABLE_NAMES[i] for i in idx[[0, -1]]] == ["platform.x", "dplatform.th3"]
    assert len(idx) == 12 and set(idx) <= set(range(GROUPS["platform"].start, 113))
    with pytest.raises(ValueError, match="unknown variable group"):
        option_candidates(("platfrom",))
    with pytest.raises(ValueError, match="unknown variable group"):
        TrainConfig(option_groups=("torso", "nope")).validate()


def _episodes(runs: list[tuple[str, np.ndarray, bool]]) -> Transitions:
    """Transitions of episodes (controller, states (n + 1, vars), falls at the end), every tick
    rewarded 0.9 and a fall −100."""
    parts: dict[str, list] = {k: [] for k in Transitions.__dataclass_fields__}
    for e, (name, x, falls) in enumerate(runs):
        n = len(x) - 1
        active, level = _ran(name, n)
        reward = np.full(n, 0.9)
        terminal = np.zeros(n, bool)
        if falls:
            reward[-1], terminal[-1] = -100.0, True
        for key, val in dict(
            x=x[:-1],
            x_next=x[1:],
            active=active,
            level=level,
            ddtheta=np.zeros((n, 12)),
            q=np.zeros((n, N_ACTIONS)),
            stance=np.zeros(n, np.int8),
            reward=reward,
            terminal=terminal,
            episode=np.full(n, e),
            tick=np.arange(n),
        ).items():
            parts[key].append(val)
    return Transitions(**{k: np.concatenate(v) for k, v in parts.items()})


def _regime_episodes(rng: np.random.Generator, n_ep: int = 40, ticks: int = 300) -> Transitions:
    """Episodes of TC1 or TE1 in one of two platform regimes seen only in the platform's pose:
    "jolt" (platform.z ≠ 0) where TE1 falls after ~100 ticks, "shake" (platform.x ≠ 0, z = 0)
    where TC1 does; otherwise an episode stands its 300 ticks."""
    runs = []
    for e in range(n_ep):
        name, jolt = ("TC1", "TE1")[e % 2], (e // 2) % 2 == 0
        falls = (name == "TE1") == jolt
        n = int(rng.integers(80, 120)) if falls else ticks
        x = np.zeros((n + 1, len(VARIABLE_NAMES)))
        x[:, PZ if jolt else PX] = rng.uniform(0.01, 0.04, n + 1) * rng.choice([-1, 1], n + 1)
        x[:, 0] = rng.normal(size=n + 1)  # a robot variable that says nothing
        runs.append((name, x, falls))
    return _episodes(runs)


def test_option_values_recover_which_controller_holds_which_regime():
    """The known answer (TC1 in the jolts, TE1 in the shaking) from the option values alone,
    on fresh states of each regime, and the stabilizer's "options" scores choose by it."""
    rng = np.random.default_rng(3)
    tr = _regime_episodes(rng)
    opts, chosen = option_values_for(tr, tr.reward, TrainConfig(min_rows=20), rng)
    assert opts is not None
    assert sorted(chosen) == ["TC1", "TE1"]  # only controllers with data get a value
    assert all(set(f) <= {PZ, PX} for f in chosen.values())  # the robot variable is no candidate
    tc, te = CONTROLLER_NAMES.index("TC1"), CONTROLLER_NAMES.index("TE1")
    for jolt in (True, False):
        for _ in range(20):
            x = np.zeros(len(VARIABLE_NAMES))
            x[PZ if jolt else PX] = rng.uniform(0.01, 0.04) * rng.choice([-1, 1])
            v, ok = opts.values(x, 0.05)
            assert ok[[tc, te]].all() and not ok[np.setdiff1d(np.arange(18), [tc, te])].any()
            assert (v[tc] > v[te]) == jolt, (jolt, v[tc], v[te])
            assert np.isneginf(v[CONTROLLER_NAMES.index("TB1")])

    from gss.learning.stabilizer import GlobalStabilizer

    me = SimpleNamespace(
        selection_kind="options",
        require_support=True,
        learned=SimpleNamespace(controller_values=lambda x: opts.values(x, 0.05)),
    )
    x = np.zeros(len(VARIABLE_NAMES))
    x[PX] = 0.03
    scores, ok = GlobalStabilizer._scores(me, x, None, None, None, FAMILIES)
    assert scores.shape == (6, 3) and ok.sum() == 2
    assert np.unravel_index(np.argmax(scores), scores.shape) == (FAMILIES.index("TE"), 0)


def test_regime_choice_counts_each_regimes_ticks_by_the_controller_that_ran():
    """The known-answer check: a regime holds while the platform rests, and the shares and
    switches per regime are those of the ticks (hand-counted)."""
    from gss.episode.run import EpisodeResult
    from gss.episode.spec import EpisodeSpec
    from gss.studies.regime_choice import regime_choice, tick_regimes

    n = 12
    vel = np.zeros((n, 6))
    vel[2:5, 2] = 0.1  # jolt-z moves z (ticks 2-4), rest (5-6) holds it
    vel[7:12, 0] = 0.1  # shake-xy moves x
    assert tick_regimes(vel).tolist() == [-1, -1, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1]
    runs = ["TC1"] * 4 + ["TE1"] * 3 + ["TE1", "TC1", "TE1", "TE1", "TE1"]
    active, level = map(np.concatenate, zip(*(_ran(c) for c in runs), strict=True))
    signals = {"t": np.arange(n) * 0.5, "platform_vel": vel, "active": active, "level": level}
    res = EpisodeResult(EpisodeSpec(), True, float("nan"), "", n, 0.0, signals)
    jolt, shake = regime_choice(res)
    assert (jolt["regime"], jolt["answer"], jolt["ticks"]) == ("jolt-z", "TC1", 5)
    assert jolt["right_family"] == pytest.approx(2 / 5) and jolt["families"]["TE"] == 0.6
    # one switch at tick 4 in 5 ticks of 0.5 s
    assert jolt["switches_per_s"] == pytest.approx(1 / 2.5)
    assert shake["right_family"] == pytest.approx(4 / 5)
    assert shake["switches_per_s"] == pytest.approx(2 / 2.5)


def test_option_values_of_a_known_chain_are_its_discounted_returns():
    """One controller runs episodes of 200 ticks that end in a fall; the platform's z says how
    far the fall is. V_TC1 at each distance is the chain's discounted return, within the
    bases' smoothing (a tenth of the return's span)."""
    rng = np.random.default_rng(5)
    n, n_ep = 200, 30
    cfg = TrainConfig(min_rows=20, option_horizon=0.5, option_features=1)
    gamma = 1.0 - 0.005 / cfg.option_horizon
    x = np.zeros((n + 1, len(VARIABLE_NAMES)))
    x[:, PZ] = (n - np.arange(n + 1)) * 1e-4  # ticks to the fall, in 0.1 mm
    tr = _episodes([("TC1", x, True)] * n_ep)
    opts, chosen = option_values_for(tr, tr.reward, cfg, rng)
    assert opts is not None and chosen == {"TC1": [PZ]}
    left = np.arange(1, n + 1)  # ticks left, the fall included
    exact = 0.9 * (1 - gamma ** (left - 1)) / (1 - gamma) - 100.0 * gamma ** (left - 1)
    tc = CONTROLLER_NAMES.index("TC1")
    learned = []
    for k in left:
        x = np.zeros(len(VARIABLE_NAMES))
        x[PZ] = k * 1e-4
        learned.append(opts.values(x, 0.05)[0][tc])
    err = np.abs(np.array(learned) - exact)
    span = exact.max() - exact.min()
    assert np.median(err) < 0.05 * span and err.max() < 0.15 * span, (np.median(err), err.max())
    assert np.all(np.diff(np.array(learned)[::20]) > 0)  # farther from the fall is worth more
