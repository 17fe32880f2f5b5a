"""The causal headroom study (gss.studies.headroom, `gss headroom`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.image import imread

from gss.cli import main
from gss.commands.headroom_cmd import points_from_rows, write_report
from gss.control.targets import motion_targets
from gss.episode.branching import EpisodeCursor
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.train import weighted_reward
from gss.studies.headroom import (
    GAMMA,
    TRACKING_WEIGHT,
    BranchPoint,
    HeadroomJob,
    Rollouts,
    detours,
    detours_by_phase,
    gait_phase,
    run_headroom,
    summarize,
)
from gss.studies.ranking_check import discounted_return
from robot_io.pybullet_plant import PlantConfig, PybulletPlant


def _point(offsets: dict[str, list[float]], base_fell=(0, 0, 0, 0)) -> BranchPoint:
    base = np.array([90.0, 95.0, 100.0, 85.0])
    names = ["TC1", *offsets]
    returns = np.array([base, *[base + np.array(v) for v in offsets.values()]])
    fell = np.zeros(returns.shape, dtype=bool)
    fell[0] = np.array(base_fell, dtype=bool)
    return BranchPoint(1000, 200, names, returns, fell)


def test_an_alternative_counts_as_better_only_by_more_than_the_minimum_gain():
    p = _point(
        {
            "TC2": [5.0, 6.0, 5.0, 6.0],  # clearly better: mean 5.5, t interval [4.6, 6.4]
            "TE1": [0.02, 0.03, 0.02, 0.03],  # "significant", but no fall moves
            "TB1": [50.0, -50.0, 40.0, -40.0],  # large and noisy
        }
    )
    g = p.gains()
    assert g[0] == pytest.approx([5.5, 5.5 - 0.9187, 5.5 + 0.9187], abs=1e-3)  # t(.975, 3) = 3.182
    assert g[1, 1] > 0 and g[2, 1] < 0
    assert p.names[p.best_better()] == "TC2"
    assert p.best_better(corrected=True) == 1
    assert _point({"TE1": [0.02, 0.03, 0.02, 0.03]}).best_better() is None
    row = p.row()
    assert (row["better"], row["best_alternative"]) == ("TC2", "TC2")
    assert row["better_gain"] == pytest.approx(5.5)


def test_bonferroni_asks_more_of_each_alternative():
    # mean 3, sd 0.816, 4 futures: the 95 % interval is above 1 (1.70), the 98.75 % one not (0.62)
    p = _point({"TC2": [2.0, 3.0, 4.0, 3.0], "TE1": [0.0] * 4, "TB1": [0.0] * 4, "TC3": [0.0] * 4})
    assert p.best_better() == 1 and p.best_better(corrected=True) is None


def test_points_round_trip_through_their_rows():
    p = _point({"TC2": [5.0, 6.0, 5.0, 6.0]}, base_fell=(1, 0, 0, 1))
    (q,) = points_from_rows([p.row()], p.min_gain)
    assert q.names == p.names and (q.seed, q.tick) == (p.seed, p.tick)
    assert np.allclose(q.returns, p.returns, atol=1e-4) and np.array_equal(q.fell, p.fell)
    assert q.support == "" and np.isnan(q.support_s) and q.phase() is None
    p.support, p.support_s = "single", 0.295
    (q,) = points_from_rows([p.row()], p.min_gain)
    assert (q.support, q.support_s, q.phase()) == ("single", 0.295, "single 0.2–0.4 s")
    # a journal row of an earlier version has no phase
    old = {k: v for k, v in p.row().items() if not k.startswith("support")}
    (q,) = points_from_rows([old], p.min_gain)
    assert q.support == "" and q.phase() is None


def test_summary_by_hand():
    better = _point({"TC2": [5.0, 6.0, 5.0, 6.0]}, base_fell=(1, 0, 0, 0))
    none = _point({"TC2": [0.0, 0.0, 0.0, 0.0]})
    s = summarize([better, none])
    assert s["branch_points"] == 2 and s["better_share"] == 0.5
    assert s["mean_gain"] == pytest.approx(5.5)
    assert s["base_stands_where_better"] == 0.75 and s["better_stands"] == 1.0
    assert s["risky_share"] == 0.5 and s["better_by_controller"] == {"TC2": 1}
    assert s["better_stands_more_share"] == 1.0  # 4/4 against 3/4 futures
    assert s["rescue_share"] == 0.0  # one future won, none lost: not significant


def test_a_rescue_is_an_alternative_standing_in_significantly_more_futures():
    names = ["TC1", "TB1"]
    returns = np.array([[0.0] * 8, [90.0] * 8])
    stand_all = np.array([[True] * 8, [False] * 8])  # base falls in all 8, TB1 in none
    five = np.array([[True] * 5 + [False] * 3, [False] * 8])  # 5 won, 0 lost: p = 1/32
    four = np.array([[True] * 4 + [False] * 4, [False] * 8])  # 4 won: p = 1/16, not below 5 %
    got = [
        summarize([BranchPoint(1, 1, names, returns, fell)])["rescue_share"]
        for fell in (stand_all, five, four)
    ]
    assert got == [1.0, 1.0, 0.0]
    assert summarize([]) == {"branch_points": 0}


def test_the_rescue_rule_takes_only_an_alternative_that_stands_in_significantly_more_futures():
    names = ["TC1", "FC1", "TC3", "FB1"]
    returns = np.array([[10.0] * 8, [60.0] * 8, [80.0] * 8, [95.0] * 8])
    fell = np.zeros((4, 8), dtype=bool)
    fell[0, :7] = True  # the base falls in 7 of the 8 futures
    fell[1, :1] = True  # FC1 in 1: 6 won, 0 lost (p = 1/64)
    fell[2, :1] = True  # TC3 in 1 too, with a larger gain: it wins the tie
    fell[3, :4] = True  # FB1 in 4: 3 won (p = 1/8), not a rescuer despite the largest gain
    p = BranchPoint(1, 1, names, returns, fell)
    assert list(p.rescuers()) == [1, 2] and names[p.best_rescue()] == "TC3"
    assert names[p.best_better()] == "FB1"  # the gain rule takes the largest gain
    # the base falls in 1 of 8 futures, the alternative in none: a gain, no rescue
    marginal = _point({"TC2": [5.0, 6.0, 5.0, 6.0]}, base_fell=(1, 0, 0, 0))
    assert marginal.best_better() == 1 and marginal.best_rescue() is None
    with pytest.raises(ValueError, match="rule"):
        HeadroomJob(EpisodeSpec("sim-tilt", 1, 1.0), ("TC2",), rule="luck")


def test_the_report_names_the_rescue_states_and_the_falls_that_have_one(tmp_path):
    names = ["TC1", "TB1", "FB1"]
    returns = np.zeros((3, 8))
    fell = np.zeros((3, 8), dtype=bool)
    fell[0, :6] = True  # the base falls in 6 of 8
    fell[2, :2] = True  # FB1 in 2: 4 won, 0 lost (p = 1/16): not a rescuer
    rescue = BranchPoint(1004, 700, names, returns, fell)  # TB1: 6 won (p = 1/64)
    none = BranchPoint(1005, 900, names, returns, np.ones((3, 8), dtype=bool))
    assert summarize([rescue, none])["rescue_states"] == [
        {"seed": 1004, "tick": 700, "futures": 8, "base_stood": 2, "rescuers": {"TB1": 8}}
    ]
    episodes = [
        {
            "seed": seed,
            "success": ok,
            "base_success": ok,
            "ticks": 10,
            "switches": 0,
            "points": [p.row() for p in pts],
        }
        for seed, ok, pts in ((1004, False, [rescue]), (1005, False, [none]), (1006, True, []))
    ]
    settings = {"controller": "TC1", "motion": "double", "min_gain": 1.0}
    text = write_report(tmp_path, episodes, settings)
    assert "falls of the base with a rescue state: 1 of 2" in text
    assert "  seed 1004 at 3.5 s: TB1 8 of 8 futures stood, the base 2" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["falls_with_rescue"] == {"falls": 2, "seeds": [1004]}
    settings["policy"] = True  # the policy's states are not the base's: no count of its falls
    assert "falls of the base" not in write_report(tmp_path, episodes, settings)
    assert "falls_with_rescue" not in json.loads((tmp_path / "summary.json").read_text())
    rescue.chosen, none.chosen = "TB1", "TC1"  # one switch; TC1 kept is none
    episodes[0].update(points=[rescue.row()], success=True, switches=1)
    episodes[1]["points"] = [none.row()]
    text = write_report(tmp_path, episodes, settings)
    want = "  seed 1004 at 3.5 s to TB1: 8 of 8 futures stood, the base 2; the policy stood, "
    assert want + "the base alone fell" in text
    assert text.count(" to TB1: ") == 1 and " to TC1" not in text


def test_detours_count_rescues_harms_and_falls_where_the_base_was_safe_by_hand():
    names = ["TC1", "TC2", "FB1"]
    returns = np.zeros((3, 8))
    safe = np.zeros((3, 8), dtype=bool)
    safe[2, :5] = True  # base and TC2 stand in all 8, FB1 falls in 5: 0 won, 5 lost (a harm)
    risky = np.zeros((3, 8), dtype=bool)
    risky[0, :6] = True  # the base falls in 6
    risky[1, :1] = True  # TC2 in 1: 5 won, 0 lost (p = 1/32, a rescue)
    risky[2, :6] = True  # FB1 in the same 6 as the base: neither
    slight = np.zeros((3, 8), dtype=bool)
    slight[2, :1] = True  # base safe, FB1 falls in 1: a fall where safe, not a harm (p = 1/2)
    points = [BranchPoint(1, k, names, returns, f) for k, f in enumerate((safe, risky, slight))]
    assert list(points[0].harmers()) == [2] and list(points[1].rescuers()) == [1]
    assert points[1].harmers().size == 0 and points[2].harmers().size == 0
    screened = BranchPoint(1, 9, ["TC1"], np.zeros((1, 8)), np.zeros((1, 8), dtype=bool))
    d = summarize([*points, screened])["detours"]
    tc2, fb1 = d["TC2"], d["FB1"]
    assert (tc2["points"], tc2["rescues"], tc2["harms"], tc2["safe_points"]) == (3, 1, 0, 2)
    assert (tc2["falls_where_safe"], tc2["futures_fallen_where_safe"]) == (0, 0)
    assert (fb1["points"], fb1["rescues"], fb1["harms"], fb1["safe_points"]) == (3, 0, 1, 2)
    # FB1 fell at both safe points, in 5 + 1 of their 16 futures
    assert fb1["falls_where_safe"] == 2 and fb1["safe_futures"] == 16
    assert fb1["futures_fallen_where_safe"] == 6


def _phased(support: str, age: float, fb1_falls: int, tick: int) -> BranchPoint:
    """A safe state (the base stands in all 8 futures) in a gait phase; FB1 falls in some."""
    fell = np.zeros((2, 8), dtype=bool)
    fell[1, :fb1_falls] = True
    return BranchPoint(1, tick, ["TC1", "FB1"], np.zeros((2, 8)), fell, None, 1.0, support, age)


def test_the_price_of_a_detour_by_gait_phase_by_hand():
    points = [
        _phased("single", 0.45, 0, 1),
        _phased("double", 0.3, 2, 2),
        _phased("single", 0.05, 4, 3),
        _phased("single", 0.1, 8, 4),
        _phased("double", 0.05, 0, 5),
        _phased("", float("nan"), 8, 6),  # phase not known: left out of the bins
    ]
    by = detours_by_phase(points)
    # double support first, then single, each by time into it
    assert list(by) == [
        "double 0.0–0.2 s",
        "double 0.2–0.4 s",
        "single 0.0–0.2 s",
        "single 0.4–0.6 s",
    ]
    early = by["single 0.0–0.2 s"]["FB1"]
    assert (early["safe_points"], early["safe_futures"], early["futures_fallen_where_safe"]) == (
        2,
        16,
        12,
    )
    assert by["single 0.4–0.6 s"]["FB1"]["futures_fallen_where_safe"] == 0
    assert by["double 0.2–0.4 s"] == detours([points[1]])
    assert sum(d["FB1"]["safe_points"] for d in by.values()) == 5
    assert summarize(points)["detours_by_phase"] == {}  # only asked for in a gait
    assert summarize(points, by_phase=True)["detours_by_phase"] == by


def test_the_report_gives_the_price_by_gait_phase_in_stepping(tmp_path):
    points = [_phased("single", 0.05, 4, 1), _phased("double", 0.3, 0, 2)]
    episodes = [
        {
            "seed": 1,
            "success": True,
            "base_success": True,
            "ticks": 10,
            "switches": 0,
            "points": [p.row() for p in points],
        }
    ]
    settings = {"controller": "TC1", "motion": "stepping", "min_gain": 1.0}
    text = write_report(tmp_path, episodes, settings)
    assert "by gait phase" in text
    assert "  double 0.2–0.4 s: 1 safe points; FB1 0 %; rescues: none" in text
    assert "  single 0.0–0.2 s: 1 safe points; FB1 50 %; rescues: none" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert list(summary["detours_by_phase"]) == ["double 0.2–0.4 s", "single 0.0–0.2 s"]
    assert imread(tmp_path / "headroom.png").shape[1] > 2000  # four panels
    settings["motion"] = "single"  # no gait: no phase table
    assert "by gait phase" not in write_report(tmp_path, episodes, settings)


def test_a_stance_ages_from_the_tick_after_lift_off_to_the_touchdown():
    targets = motion_targets("stepping", np.random.default_rng(3), 8.0)
    steps = targets.motion.footsteps
    assert steps
    start = targets.phase_start
    assert (start[: steps[0].tick_lift + 1] == 0).all()  # the initial stand
    for st in steps:
        single = slice(st.tick_lift + 1, st.tick_land)
        assert (start[single] == st.tick_lift + 1).all()
        assert start[st.tick_land] == st.tick_land  # double support from the touchdown


@pytest.fixture(scope="module")
def plant():
    p = PybulletPlant(PlantConfig(sensor_noise=True))
    yield p
    p.close()


def test_the_base_rolled_out_on_the_episodes_own_future_is_the_episodes_return(plant):
    spec = EpisodeSpec("sim-tilt", 1002, 1.5, "platform", controller="TC1")
    ref = run_episode(spec, plant=PybulletPlant(PlantConfig(sensor_noise=True)))
    job = HeadroomJob(spec, ("TC2",), futures=2, horizon=0.5)
    rollouts = Rollouts(job, plant)
    cursor = EpisodeCursor(spec, plant)
    k = 80
    while cursor.k < k:
        cursor.advance()
    saved = cursor.save()
    rollouts.other.load(saved, "TC1")  # the trunk's own trajectory: its own future
    got, fell = rollouts._rollout("TC1")
    r = ref.signals["reward"][k + 1 : k + 1 + rollouts.horizon]
    want = discounted_return(weighted_reward(r, np.zeros(len(r), bool), TRACKING_WEIGHT), GAMMA)
    assert not fell and got == want


def test_the_improved_policy_switches_only_when_an_alternative_is_better(plant):
    spec = EpisodeSpec("sim-tilt", 1002, 1.2, "platform", controller="TC1")
    kw = dict(futures=2, every=0.5, start=0.25, window=0.5, horizon=0.3, policy=True)
    never = run_headroom(HeadroomJob(spec, ("TB2",), min_gain=np.inf, **kw), plant)
    base = run_episode(spec)
    assert never.switches == 0 and never.points and all(p.chosen == "TC1" for p in never.points)
    assert (never.success, never.ticks) == (base.success, base.ticks) == (never.base_success, 240)
    always = run_headroom(HeadroomJob(spec, ("TB2",), min_gain=-np.inf, screen=False, **kw), plant)
    assert always.switches == len(always.points) > 0
    assert all(p.chosen == "TB2" for p in always.points)
    # the same points by the rescue rule: nothing falls within these short rollouts
    rescue = run_headroom(
        HeadroomJob(spec, ("TB2",), min_gain=-np.inf, screen=False, rule="rescue", **kw), plant
    )
    assert rescue.switches == 0 and (rescue.success, rescue.ticks) == (base.success, base.ticks)


def test_alternatives_are_skipped_only_where_the_base_stands_in_every_future(plant):
    spec = EpisodeSpec("sim-tilt", 1004, 5.0, "platform", controller="TC1")
    kw = dict(futures=3, every=1.0, start=2.5, horizon=1.0)  # TC1 falls on this seed at 4.4 s
    points = run_headroom(HeadroomJob(spec, ("TB1",), **kw), plant).points
    assert points
    for p in points:
        assert (len(p.names) == 1) == (not p.fell[0].any())
    assert any(len(p.names) == 2 for p in points)


def test_a_branch_point_knows_where_in_its_gait_the_base_is(plant):
    spec = EpisodeSpec("static", 3, 6.0, controller="TC1", motion="stepping")
    cursor = EpisodeCursor(spec, plant)
    seen = {}
    while cursor.k <= 460:  # 2.3 s: 0.3 s after the first planned lift-off
        if cursor.k in (100, 460):
            seen[cursor.k] = gait_phase(cursor)
        cursor.advance()
    assert seen[100] == ("double", pytest.approx(0.5))  # the initial stand
    support, age = seen[460]
    assert support == "single" and 0.0 < age <= 0.3  # the gate may hold a lift-off back


def test_headroom_command_writes_its_tables_and_figure(tmp_path, capsys):
    out = tmp_path / "hr"
    out.mkdir()
    other = json.dumps({"key": "TC1|other settings|1000", "ok": True, "result": {}})
    (out / "episodes.jsonl").write_text(other + "\n")  # an earlier study in the same folder
    rc = main(
        [
            "headroom",
            "--episodes",
            "1",
            "--duration",
            "1.0",
            "--futures",
            "2",
            "--horizon",
            "0.3",
            "--window",
            "0.2",
            "--candidates",
            "TC2",
            "--policy",
            "--rule",
            "rescue",
            "--all-points",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "improved policy (rule rescue): " in text and "branch points: " in text
    assert "a detour to each alternative" in text and "  TC2: " in text
    assert "also holds 1 episode run with other settings: kept" in text
    assert (out / "episodes.jsonl").read_text().startswith(other)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 1 and summary["branch_points"] >= 1
    assert summary["settings"]["rule"] == "rescue"
    assert summary["detours_by_phase"] == {}  # double stance has no gait
    assert all(
        r["support"] == "double"
        for r in json.loads((out / "episodes.jsonl").read_text().splitlines()[1])["result"][
            "points"
        ]
    )
    assert (out / "headroom.png").stat().st_size > 0
    assert (out / "headroom.csv").read_text().startswith("seed,tick,base")


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--candidates", "FC1"], "not a Table 5 controller of the double motion"),
        (["--policy", "--before-fall", "2"], "--before-fall"),
        (["--policy", "--every", "0.2", "--window", "0.5"], "at least --window"),
        (["--futures", "1"], "--futures"),
        (["--rule", "rescue"], "give --policy too"),
    ],
)
def test_headroom_refuses_bad_settings(tmp_path, capsys, args, needle):
    assert main(["headroom", "--out", str(tmp_path / "x"), *args]) != 0
    assert needle in capsys.readouterr().err
