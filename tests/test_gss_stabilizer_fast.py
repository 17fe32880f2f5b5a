"""The learned stabilizer's short cut: a tick that keeps its controller evaluates only that
controller's values, and gives the same episode as the full evaluation bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from gss.control.controllers import selection
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel
from gss.learning.stabilizer import GlobalStabilizer

# Eq. 16 over the Table 5 controllers' action values, at its own floor and without a home
PAPER = "gss?selection=controllers&home=none&floor=0.6"


@pytest.fixture(scope="module")
def embedded() -> GssModel:
    return GssModel.load()


def test_subset_bank_gives_the_whole_banks_values(embedded):
    bank = embedded.values
    rng = np.random.default_rng(3)
    groups = rng.choice(bank.n_groups, size=9, replace=False)
    sub = bank.subset(groups)
    rows = np.concatenate([np.arange(bank.offsets[g], bank.offsets[g + 1]) for g in groups])
    assert sub.n_groups == 9 and int(sub.offsets[-1]) == len(rows)
    for _ in range(5):
        x = rng.normal(size=bank.n_vars) * 0.3
        whole, near = bank.mean_at(x, embedded.q)
        part, near_part = sub.mean_at(x, embedded.q[rows])
        np.testing.assert_array_equal(part, whole[groups])  # exactly, not approximately
        np.testing.assert_array_equal(near_part, near[groups])


def test_level_values_are_the_full_evaluation_at_those_entries(embedded):
    rng = np.random.default_rng(4)
    for fam, level in (("TC", 1), ("TB", 2), ("FE", 3)):
        acts = selection(fam)
        for _ in range(3):
            x = rng.normal(size=embedded.values.n_vars) * 0.3
            v, sup = embedded.action_values(x)
            pv, psup = embedded.level_values(x, acts, level)
            np.testing.assert_array_equal(pv[acts, level - 1], v[acts, level - 1])
            np.testing.assert_array_equal(psup[acts, level - 1], sup[acts, level - 1])
            other = np.ones(v.shape, dtype=bool)
            other[acts, level - 1] = False
            assert np.all(pv[other] == -np.inf) and not psup[other].any()


@pytest.mark.parametrize(
    "motion, preset, seed", [("single", "sim-tilt", 1002), ("double", "sim-tilt", 1004)]
)
def test_short_cut_changes_nothing(monkeypatch, motion, preset, seed):
    spec = EpisodeSpec(preset=preset, seed=seed, duration=3.0, controller=PAPER, motion=motion)
    taken = []
    keep = GlobalStabilizer._keep_current

    def counting(self, *a):
        out = keep(self, *a)
        taken.append(out is not None)
        return out

    monkeypatch.setattr(GlobalStabilizer, "_keep_current", counting)
    fast = run_episode(spec)
    monkeypatch.setattr(GlobalStabilizer, "_keep_current", lambda self, *a: None)
    full = run_episode(spec)
    assert fast.ticks == full.ticks and fast.success == full.success
    assert sorted(fast.signals) == sorted(full.signals)
    for key in fast.signals:
        np.testing.assert_array_equal(fast.signals[key], full.signals[key], err_msg=key)
    assert np.mean(taken) > 0.5  # the short cut is what most ticks took


def test_one_controllers_score_is_its_entry_of_all_scores_within_its_bound():
    st = GlobalStabilizer.__new__(GlobalStabilizer)  # only omega is read
    st.omega = 0.1
    rng = np.random.default_rng(5)
    families = ("TC", "TE", "TB", "FC", "FE", "FB")
    for k in range(300):
        fam, level = families[k % 6], 1 + k % 3
        acts = selection(fam)
        v = np.full((35, 3), -np.inf)
        v[acts, level - 1] = rng.normal(size=12) * 10.0
        if k % 4 == 0:
            v[acts[k % 12], level - 1] = np.nan  # unsupported: counts as −UNSUPPORTED
        b = rng.normal(size=(35, 12))
        b[acts[0]] = 0.0 if k % 5 == 0 else b[acts[0]]  # a zero row: no mutual influence
        full = st.controller_scores(v, b, families)[families.index(fam), level - 1]
        one, bound = st.controller_score(v, b, fam, level)
        assert 0.0 < bound < 1e-6 * (1.0 + abs(full))
        assert abs(one - full) <= bound * 1e-3  # the bound is far above the rounding


def test_a_score_near_the_floor_is_decided_by_the_full_rules_sum(monkeypatch):
    """Within its rounding bound of the floor, a score decides nothing: the full rule's sum does.

    The one-controller score is replaced by one that says "above the floor" but too close to
    call; the episode (where the full rule leaves TC1 once) must still be the full rule's."""
    spec = EpisodeSpec(
        preset="sim-tilt",
        seed=1002,
        duration=2.0,
        controller="gss?selection=controllers&home=none&floor=0.95",
        motion="single",
    )
    full = GlobalStabilizer.controller_scores
    asked, chosen = [], []
    best = GlobalStabilizer._best_controller

    def close_call(self, v, b, family, level):
        return self.floor_value + 0.5, 1.0

    def counting(self, *a):
        asked.append(1)
        return full(self, *a)

    def recording(self, *a):
        out = best(self, *a)
        chosen.append(self.current)
        return out

    monkeypatch.setattr(GlobalStabilizer, "controller_score", close_call)
    monkeypatch.setattr(GlobalStabilizer, "controller_scores", counting)
    fast = run_episode(spec)
    n_asked = len(asked)
    monkeypatch.setattr(GlobalStabilizer, "_keep_current", lambda self, *a: None)
    monkeypatch.setattr(GlobalStabilizer, "_best_controller", recording)
    ref = run_episode(spec)
    assert n_asked > 100  # every tick past the dwell asked the full sum
    assert len(set(chosen)) > 1  # the full rule switched: trusting the close call would not
    for key in ref.signals:
        np.testing.assert_array_equal(fast.signals[key], ref.signals[key], err_msg=key)


def test_one_controllers_option_value_is_its_entry_of_all(embedded):
    opts = embedded.options
    rng = np.random.default_rng(6)
    for _ in range(20):
        x = rng.normal(size=embedded.values.n_vars) * 0.3
        v, ok = opts.values(x, 0.05)
        for c in range(len(v)):
            assert opts.value_of(x, c, 0.05) == (v[c], ok[c])


@pytest.mark.parametrize(
    "controller, motion",
    [
        ("gss?selection=options&home=TC2&floor=0.8", "single"),  # leaves home and comes back
        ("gss?selection=options&home=none&floor=0.3", "single"),
        ("gss?selection=options&home=TC1&floor=0.3", "double"),
    ],
)
def test_options_short_cut_changes_nothing(monkeypatch, embedded, controller, motion):
    """In "options" mode a tick that keeps its controller evaluates only the home's and the
    current controller's values; the episode, every choice, its score and the dwell count are
    the full rule's."""
    assert embedded.options is not None, "the embedded model has controller values"
    spec = EpisodeSpec(
        preset="sim-tilt", seed=1002, duration=3.0, controller=controller, motion=motion,
        impact="platform",
    )  # fmt: skip
    taken: list[bool] = []
    kept = GlobalStabilizer._kept_option
    choose = GlobalStabilizer._option_choice

    def counting(self, *a):
        out = kept(self, *a)
        taken.append(out is not None)
        return out

    def run(log: list) -> object:
        def recording(self, *a):
            choice, level = choose(self, *a)
            log.append((self.current, level, self._held, choice.objective))
            return choice, level

        monkeypatch.setattr(GlobalStabilizer, "_option_choice", recording)
        return run_episode(spec)

    fast_log: list = []
    full_log: list = []
    monkeypatch.setattr(GlobalStabilizer, "_kept_option", counting)
    fast = run(fast_log)
    monkeypatch.setattr(GlobalStabilizer, "_kept_option", lambda self, *a: None)
    full = run(full_log)
    assert fast.ticks == full.ticks and fast.success == full.success
    for key in full.signals:
        np.testing.assert_array_equal(fast.signals[key], full.signals[key], err_msg=key)
    assert fast_log == full_log
    if "home=TC2" in controller:  # the rule left the home and came back
        away = [c != ("TC", 2) for c, *_ in full_log]
        assert any(away) and not away[-1]
        assert any(taken) and not all(taken)  # some ticks took the short cut, some needed all
    else:
        assert np.mean(taken) > 0.5  # the short cut is what most ticks took


def test_options_short_cut_is_the_full_rule_in_every_branch(monkeypatch, embedded):
    """Random states of the rule (home, floor, current controller, dwell count, usable
    families) and random scores: the short cut's choice, score and bookkeeping are the full
    rule's wherever it decides, and it decides in each of its branches."""
    from gss.catalog import CONTROLLER_NAMES, parse_controller
    from gss.learning.stabilizer import UNSUPPORTED

    st = GlobalStabilizer(embedded, selection="options")
    rng = np.random.default_rng(11)
    names = [parse_controller(n) for n in CONTROLLER_NAMES]
    table: dict = {}
    monkeypatch.setattr(GlobalStabilizer, "_option_score", lambda self, x, c: table[c])
    decided = set()
    for _ in range(4000):
        fams = ("TC", "TE", "TB", "FC", "FE", "FB") if rng.random() < 0.5 else ("TC", "TE", "TB")
        scores = rng.normal(1000.0, 60.0, size=(len(fams), 3))
        scores[rng.random(scores.shape) < 0.1] = -UNSUPPORTED
        table.clear()
        table.update({(f, lv + 1): scores[i, lv] for i, f in enumerate(fams) for lv in range(3)})
        pick = [None, *names]
        home, cur = pick[rng.integers(len(pick))], pick[rng.integers(len(pick))]
        floor = None if rng.random() < 0.3 else float(rng.normal(1000.0, 60.0))
        held = int(rng.integers(0, 2 * st.dwell_ticks))
        st.home, st.floor_value = home, floor
        st.current, st._held = cur, held
        kept = st._kept_option(None, fams)
        if kept is None:
            continue
        st.current, st._held = cur, held
        fast, fast_level = st._option_choice(None, fams)
        after = (st.current, st._held)
        st.current, st._held = cur, held
        full, full_level = st._best_controller(scores, None, fams)
        assert (fast_level, fast.objective, after) == (
            full_level,
            full.objective,
            (st.current, st._held),
        )
        np.testing.assert_array_equal(fast.selected, full.selected)
        home_in = home is not None and home[0] in fams
        decided.add((home_in, cur is None, cur == home, kept[0] == cur, held >= st.dwell_ticks))
    # home kept before the dwell, home trusted, back home, away kept, no home: current kept
    branches = {
        (True, True, False, False, False),
        (True, False, True, True, True),
        (True, False, False, False, True),
        (True, False, False, True, True),
        (False, False, False, True, True),
        (False, False, False, True, False),
    }
    assert branches <= decided
