"""Action selection (Eq. 16–17) against exhaustive search."""

from __future__ import annotations

import numpy as np
import pytest

from gss.control.control_law import mutual_influence
from gss.learning.selection import exhaustive, objective, select_actions


@pytest.mark.parametrize("m,n,cond_max", [(7, 3, 200.0), (8, 4, 1e3), (10, 4, np.inf)])
def test_matches_exhaustive(m, n, cond_max):
    for seed in range(150):
        rng = np.random.default_rng(seed)
        b = rng.normal(size=(m, n))
        if seed % 3 == 0:  # a near-duplicate row makes some subsets ill-conditioned
            b[1] = b[0] * 1.001 + 1e-3 * rng.normal(size=n)
        v = rng.normal(size=m)
        omega = rng.uniform(0.0, 2.0)
        got = select_actions(v, b, n, omega, cond_max=cond_max, starts=m)
        ref = exhaustive(v, b, n, omega, cond_max=cond_max)
        assert got.feasible == ref.feasible
        assert got.objective == pytest.approx(ref.objective, abs=1e-9), seed


def test_full_size_feasible_and_respects_unsupported():
    rng = np.random.default_rng(3)
    b = rng.normal(size=(35, 12))
    v = rng.normal(size=35)
    v[[0, 5, 9]] = -np.inf  # no data support
    ch = select_actions(v, b, 12, omega=0.5)
    assert len(ch.selected) == 12 and len(set(ch.selected)) == 12
    assert ch.feasible and ch.cond <= 1e4
    assert not set(ch.selected) & {0, 5, 9}
    clean = np.where(np.isfinite(v), v, v[np.isfinite(v)].min() - 1e6)
    assert ch.objective == pytest.approx(
        objective(clean, mutual_influence(b), ch.selected, 0.5), rel=1e-12
    )


def test_singular_rows_avoided():
    rng = np.random.default_rng(0)
    b = rng.normal(size=(6, 3))
    b[1] = b[0]  # identical rows: any selection holding both is singular
    v = np.array([10.0, 10.0, 0.0, 0.0, 0.0, 0.0])
    ch = select_actions(v, b, 3, omega=0.0)
    assert not {0, 1} <= set(ch.selected) and ch.feasible


@pytest.mark.parametrize("m,n", [(7, 4), (9, 5)])
def test_required_actions_match_exhaustive(m, n):
    """With required actions (the double-stance foot constraint) greedy+swaps = enumeration."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        v = rng.normal(size=m)
        b = rng.normal(size=(m, n))
        req = rng.choice(m, 2, replace=False)
        got = select_actions(v, b, n, omega=0.3, starts=m, required=req)
        ref = exhaustive(v, b, n, omega=0.3, required=req)
        assert set(req) <= set(got.selected)
        assert got.objective == pytest.approx(ref.objective, abs=1e-9)


def _selector(**state):
    """The attributes GlobalStabilizer._best_controller reads, defaults overridden by `state`."""
    from types import SimpleNamespace

    from gss.learning.stabilizer import GlobalStabilizer

    base = dict(omega=0.1, margin=0.5, dwell_ticks=1, current=None, _held=0, require_support=False)
    base["home"] = None
    me = SimpleNamespace(**{**base, "floor_value": None, "selection_kind": "controllers", **state})
    me.controller_scores = lambda v, b, fams: GlobalStabilizer.controller_scores(me, v, b, fams)
    me._home_in = lambda fams: GlobalStabilizer._home_in(me, fams)
    return me


def _choose(me, v, sup, b, families):
    """One "controllers" choice as a tick makes it: the scores and support, then the rules."""
    from gss.learning.stabilizer import GlobalStabilizer

    scores, ok = GlobalStabilizer._scores(me, None, v, sup, b, families)
    return GlobalStabilizer._best_controller(me, scores, ok, families)


def _random_case(rng: np.random.Generator):
    """Small random values and rows, the written-out scores, their best and a random current."""
    from gss.catalog import FAMILIES

    v, b = rng.normal(scale=0.3, size=(35, 3)), rng.normal(size=(35, 12))
    plain = _plain_scores(v, b, FAMILIES)
    best = max(plain, key=plain.__getitem__)
    return v, b, plain, best, list(plain)[rng.integers(len(plain))]


def _plain_scores(v: np.ndarray, b: np.ndarray, families) -> dict:
    """Σ V_jk − ω Σ c_ij (ω = 0.1) of every (family, level), written out with indexed sums."""
    from gss.control.controllers import selection
    from gss.learning.stabilizer import UNSUPPORTED

    c = mutual_influence(b)
    vv = np.where(np.isfinite(v), v, -UNSUPPORTED)
    return {
        (f, lv): vv[selection(f), lv - 1].sum() - 0.1 * c[np.ix_(selection(f), selection(f))].sum()
        for f in families
        for lv in (1, 2, 3)
    }


def test_controller_scores_equal_a_plain_sum_over_every_family_and_level():
    """The stabilizer's vectorised "controllers" selection against the sums written out."""
    from gss.catalog import FAMILIES
    from gss.control.controllers import selection

    rng = np.random.default_rng(11)
    for trial in range(200):
        v = rng.normal(size=(35, 3))
        v[rng.random((35, 3)) < 0.1] = -np.inf
        b = rng.normal(size=(35, 12))
        families = FAMILIES if trial % 2 else ("TC", "TE", "TB")
        plain = _plain_scores(v, b, families)
        want = max(plain, key=plain.__getitem__)
        me = _selector()
        choice, level = _choose(me, v, np.ones((35, 3), bool), b, families)
        assert (me.current, level) == (want, want[1])
        assert choice.objective == pytest.approx(plain[want])
        assert list(choice.selected) == list(selection(want[0]))
        table = me.controller_scores(v, b, families)  # the whole table, as check-ranking reads it
        np.testing.assert_allclose(
            table, [[plain[(f, lv)] for lv in (1, 2, 3)] for f in families], rtol=1e-12
        )


def test_controller_selection_holds_the_current_one_within_its_margin_and_dwell():
    from gss.catalog import FAMILIES

    rng = np.random.default_rng(12)
    kept = switched = 0
    for _ in range(300):
        v, b, plain, best, cur = _random_case(rng)
        held = int(rng.integers(0, 6))
        me = _selector(dwell_ticks=3, current=cur, _held=held)
        _choose(me, v, np.ones((35, 3), bool), b, FAMILIES)
        stay = held < 3 or plain[best] <= plain[cur] + 0.5
        assert me.current == (cur if stay else best)
        assert me._held == (held + 1 if me.current == cur else 1)
        kept += stay and cur != best
        switched += not stay
    assert kept > 20 and switched > 20  # both branches were exercised


def test_controller_selection_needs_data_support_to_switch():
    """A controller whose values lack support at x is never switched to, an unsupported current
    one is left for the best supported one, with nothing supported the current one is kept,
    and before any choice the plain largest score decides."""
    from gss.control.controllers import selection

    rng = np.random.default_rng(13)
    fams = ("TC", "TE", "TB")
    for _ in range(100):
        v, b = rng.normal(size=(35, 3)), rng.normal(size=(35, 12))
        plain = _plain_scores(v, b, fams)
        best = max(plain, key=plain.__getitem__)
        sup = np.ones((35, 3), bool)
        sup[selection(best[0])[rng.integers(12)], best[1] - 1] = False  # one value unsupported
        me = _selector(margin=0.0, require_support=True)
        _choose(me, v, sup, b, fams)
        rest = {k: x for k, x in plain.items() if sup[selection(k[0]), k[1] - 1].all()}
        assert best not in rest
        assert me.current == max(rest, key=rest.__getitem__)  # the best supported one
        me.current, me._held, me.margin = best, 5, 1e6  # running the unsupported one: it is
        _choose(me, v, sup, b, fams)  # left, whatever the margin
        assert me.current == max(rest, key=rest.__getitem__)
        me._held = 5
        _choose(me, v, np.zeros((35, 3), bool), b, fams)
        assert me.current == max(rest, key=rest.__getitem__)  # nothing supported: kept
        me.current = None
        _choose(me, v, np.zeros((35, 3), bool), b, fams)
        assert me.current == best


def test_controller_selection_keeps_a_current_controller_above_the_floor():
    """At or above the floor the current controller is kept whatever the others score; below
    it the margin rule decides, and before any choice the largest score does."""
    from gss.catalog import FAMILIES

    rng = np.random.default_rng(14)
    kept_high = switched_low = 0
    for _ in range(300):
        v, b, plain, best, cur = _random_case(rng)
        floor = plain[cur] + rng.choice([-1e-6, 1e-6])  # just below or just above
        me = _selector(current=cur, _held=5, floor_value=floor)
        _choose(me, v, np.ones((35, 3), bool), b, FAMILIES)
        stay = plain[cur] >= floor or plain[best] <= plain[cur] + 0.5
        assert me.current == (cur if stay else best)
        kept_high += plain[cur] >= floor and plain[best] > plain[cur] + 0.5
        switched_low += not stay
        me.current = None
        _choose(me, v, np.ones((35, 3), bool), b, FAMILIES)
        assert me.current == best
    assert kept_high > 20 and switched_low > 20  # both branches were exercised


def test_a_home_controller_starts_the_episode_and_is_left_only_below_the_floor():
    """Home: the first choice; kept while its score is at the floor (or within the dwell, or
    when nothing beats it by the margin); below the floor left for the best; taken back once its
    score is at the floor again; away from home below its floor, the plain rule decides."""
    from gss.catalog import FAMILIES

    rng = np.random.default_rng(21)
    sup = np.ones((35, 3), bool)
    left = returned = 0
    for _ in range(300):
        v, b, plain, best, other = _random_case(rng)
        home = list(plain)[rng.integers(len(plain))]
        floor = plain[home] + rng.choice([-1e-6, 1e-6])
        trusted = plain[home] >= floor

        def pick(current, held, dwell=1, v=v, b=b, home=home, floor=floor):
            me = _selector(current=current, _held=held, floor_value=floor, home=home)
            me.dwell_ticks = dwell
            _choose(me, v, sup, b, FAMILIES)
            return me

        assert pick(None, 0).current == home and pick(None, 0)._held == 1
        at_home = pick(home, 5)
        goes = not trusted and plain[best] > plain[home] + 0.5
        assert at_home.current == (best if goes else home)
        assert at_home._held == (1 if goes and best != home else 6)
        assert pick(home, 0, dwell=5).current == home  # within the dwell
        left += goes and best != home
        if other != home:
            away = pick(other, 5)
            plain_rule = pick(other, 5, home=None)
            assert away.current == (home if trusted else plain_rule.current)
            returned += trusted
            assert pick(other, 0, dwell=5).current == other  # within the dwell
    assert left > 20 and returned > 20  # both ways were exercised


def test_without_a_floor_the_home_is_only_where_the_episode_starts():
    from gss.catalog import FAMILIES

    rng = np.random.default_rng(22)
    for _ in range(100):
        v, b, plain, best, cur = _random_case(rng)
        home = list(plain)[rng.integers(len(plain))]
        me = _selector(home=home)
        _choose(me, v, np.ones((35, 3), bool), b, FAMILIES)
        assert me.current == home
        me._held = 5
        _choose(me, v, np.ones((35, 3), bool), b, FAMILIES)
        assert me.current == (best if plain[best] > plain[home] + 0.5 else home)


def test_a_home_is_a_table_5_controller_or_none():
    from gss.learning.stabilizer import GlobalStabilizer, check_home, check_learned, parse_learned

    assert check_home("TC1") == {(None, False): ("TC", 1)}
    assert check_home("FB3") == {(None, False): ("FB", 3)}
    assert check_home(None) == {} and check_home("none") == {}
    assert parse_learned("gss?home=TE2") == (None, {"home": "TE2"})
    assert GlobalStabilizer(home="TB2").home == ("TB", 2)
    for bad in ("TC4", "track1", "fixed", "gss", "", "TC1/", "single:"):
        with pytest.raises(ValueError, match="home must be a Table 5 controller"):
            check_learned(f"gss?home={bad}")


def test_a_home_may_differ_per_motion_and_after_the_first_impact():
    from gss.control.targets import motion_targets
    from gss.learning.stabilizer import GlobalStabilizer, check_home, check_learned, home_for

    homes = check_home("single+impacts:FC2/TC1")
    assert homes == {("single", True): ("FC", 2), (None, False): ("TC", 1)}
    assert home_for(homes, "single", False) == ("TC", 1)
    assert home_for(homes, "single", True) == ("FC", 2)
    assert home_for(homes, "stepping", True) == ("TC", 1)
    both = check_home("stepping:TB2/impacts:TC3/double+impacts:TC2")
    assert both == {
        ("stepping", False): ("TB", 2),
        (None, True): ("TC", 3),
        ("double", True): ("TC", 2),
    }
    # the most specific entry: motion and impacts, impacts, motion, the default
    assert home_for(both, "double", True) == ("TC", 2)
    assert home_for(both, "stepping", True) == ("TC", 3)
    assert home_for(both, "stepping", False) == ("TB", 2)
    assert home_for(both, "single", False) is None  # no default: no home
    for motion, home in (("single", ("FC", 2)), ("double", ("TC", 1)), ("stepping", ("TC", 1))):
        g = GlobalStabilizer(home="single:FC2/TC1", motion=motion_targets(motion))
        assert g.home == home
    for bad, match in (
        ("walk:TC1", "unknown motion 'walk'"),
        ("double:FC2/TC1", "FC2 does not apply to double"),
        ("TC1/TC2", "names the default twice"),
        ("single:FC2/single:TC1", "names single twice"),
        ("single+jolts:FC2", "only '\\+impacts' may follow"),
        ("single+:FC2", "only '\\+impacts' may follow"),
    ):
        with pytest.raises(ValueError, match=match):
            check_learned(f"gss?home={bad}")


def test_the_impact_home_takes_over_at_the_platforms_first_jolt_and_not_before():
    """Along seeded Section 5.1 trajectories at the control period: with impacts the home
    changes within a tick of the first one, without them it never does."""
    from gss.catalog import CONTROL_DT
    from gss.control.targets import motion_targets
    from gss.learning.stabilizer import IMPACT_ACC, GlobalStabilizer
    from platform_sim.impacts import ImpactConfig
    from platform_sim.motion import generate_motion

    cfg = ImpactConfig()
    assert 2.0 * cfg.rate_step / cfg.ramp > 2.0 * IMPACT_ACC  # the ramp's peak, well above
    g = GlobalStabilizer(home="single+impacts:FC2/TC1", motion=motion_targets("single"))
    for seed in range(6):
        for impacts in (None, cfg):
            traj = generate_motion(
                "sim-tilt", np.random.default_rng(seed), 12.0, CONTROL_DT, impacts
            )
            g.reset()
            seen = None
            for k in range(len(traj)):
                g._see_impacts(traj.acc[k])
                if g.impacted and seen is None:
                    seen = traj.t[k]
                    assert g.home == ("FC", 2)
            if impacts is None:
                assert seen is None and g.home == ("TC", 1)
            else:
                first = traj.impact_times[0]
                assert first <= seen <= first + cfg.ramp + CONTROL_DT
    g.reset()
    assert (g.impacted, g.home) == (False, ("TC", 1))


def test_a_foot_home_acts_as_its_torso_counterpart_without_a_free_swing_foot():
    from gss.control.targets import motion_targets
    from gss.learning.stabilizer import GlobalStabilizer

    g = GlobalStabilizer(home="FE3", motion=motion_targets("single"))
    assert g._home_in(("TC", "TE", "TB", "FC", "FE", "FB")) == ("FE", 3)
    assert g._home_in(("TC", "TE", "TB")) == ("TE", 3)  # double support: TE3, as FE3 runs
    assert GlobalStabilizer(home="none")._home_in(("TC", "TE", "TB")) is None


def test_the_floor_is_a_fraction_of_the_standing_return():
    from gss.learning.stabilizer import GlobalStabilizer

    # the standing return of the values the selection scores by: the action values' horizon
    # for "controllers", the controller values' for "options"
    g = GlobalStabilizer(floor=0.7, selection="controllers")
    assert g.floor_value == pytest.approx(0.7 / (1.0 - g.learned.meta["gamma"]))
    o = GlobalStabilizer(floor=0.7, selection="options")
    assert o.floor_value == pytest.approx(0.7 / (1.0 - o.learned.options.gamma))
    assert GlobalStabilizer(floor=0).floor_value is None  # off
    # without a floor or selection, the model's own (`gss train --floor/--selection`)
    d = GlobalStabilizer()
    meta = d.learned.meta
    gamma = o.learned.options.gamma if d.selection_kind == "options" else meta["gamma"]
    assert d.selection_kind == meta.get("selection", "controllers")
    assert d.floor_value == pytest.approx(meta.get("floor", 0.6) / (1.0 - gamma))
    for bad in (1.0, 70.0, -0.5):
        with pytest.raises(ValueError, match="floor is a fraction"):
            GlobalStabilizer(floor=bad)


def test_learned_stabilizer_options_parse_and_bad_ones_are_refused():
    from gss.learning.stabilizer import parse_learned

    path, opts = parse_learned("gss:m.npz?selection=controllers&margin=2&dwell=0.1&support=1")
    assert path == "m.npz"
    assert opts == {"selection": "controllers", "margin": 2.0, "dwell": 0.1, "support": True}
    assert parse_learned("gss?support=0") == (None, {"support": False})
    assert parse_learned("gss?floor=0.7") == (None, {"floor": 0.7})
    with pytest.raises(ValueError, match="support must be 0 or 1"):
        parse_learned("gss?support=yes")
    with pytest.raises(ValueError, match="unknown option"):
        parse_learned("gss?speed=3")
