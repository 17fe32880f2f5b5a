"""`gss check-ranking`: branched episodes, rollout returns against the learned scores."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gss.cli import main
from gss.control.targets import MotionTargets
from gss.episode.factory import make_controller
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec, episode_rngs
from gss.learning.model import GssModel
from gss.motions import make_motion
from gss.studies.ranking_check import (
    RankingJob,
    check_episode,
    discounted_return,
    rescore,
    window_ticks,
)
from gss.studies.ranking_report import (
    Checkpoint,
    RankingReport,
    checkpoints_from_rows,
    controller_r2,
    score_bias,
    separation_auc,
)
from platform_sim.impacts import ImpactConfig
from platform_sim.motion import generate_motion
from robot_io.pybullet_plant import PlantConfig, PybulletPlant


def _checkpoint(scores, returns, fell, current=None) -> Checkpoint:
    fell = np.array(fell, bool)
    return Checkpoint(
        7,
        100,
        [f"TC{i + 1}" for i in range(len(scores))],
        np.array(scores, float),
        np.array(returns, float),
        fell,
        np.where(fell, 0.5, np.nan),
        current,
    )


def test_window_and_return_by_hand():
    assert window_ticks(0.5) == 7  # 0.5^7 = 0.0078 ≤ 0.01 < 0.5^6
    assert window_ticks(0.99) == 459
    with pytest.raises(ValueError):
        window_ticks(1.0)
    assert discounted_return(np.array([1.0, 1.0, -100.0]), 0.5) == pytest.approx(1 + 0.5 - 25)


def test_checkpoint_metrics_by_hand():
    c = _checkpoint([3.0, 2.0, 1.0], [10.0, 30.0, 20.0], [True, False, False], current="TC2")
    assert c.critical and c.picked() == 0
    assert c.regret() == pytest.approx(20.0)
    assert c.rank_correlation() == pytest.approx(-0.5)  # ranks (3,2,1) against (1,3,2)
    assert not _checkpoint([1, 1], [5, 6], [False, False]).critical
    assert np.isnan(_checkpoint([1, 1], [5, 6], [False, False]).rank_correlation())
    s = RankingReport([c]).summary()
    assert s["critical"] == 1 and s["top1"] == 0.0
    assert s["critical_picked_stands"] == 0.0
    assert s["critical_random_stands"] == pytest.approx(2 / 3)
    assert s["critical_current_stands"] == 1.0
    assert s["fall_auc"] == 0.0  # the faller has the largest score
    assert s["critical_best_fixed"] == "TC2" and s["critical_best_fixed_stands"] == 1.0
    named = [line for line in RankingReport([c]).text().splitlines() if "(TC2)" in line]
    assert len(named) == 1 and "best single controller" in named[0]


def test_controller_r2_by_hand():
    """Differences between controllers that are the same in each state: R² 1; others less."""
    a = _checkpoint([3.0, 1.0], [10.0, 4.0], [False, False])
    b = _checkpoint([3.0, 1.0], [6.0, 8.0], [False, False])
    assert controller_r2([a, b], "scores") == pytest.approx(1.0)
    # returns centred per checkpoint: TC1 {3, −1}, TC2 {−3, 1}; SS_within 8 + 8, SS_total 20
    assert controller_r2([a, b], "returns") == pytest.approx(1 - 16 / 20)


def test_score_bias_by_hand():
    """Median return − score per controller, and the report names the extremes."""
    a = _checkpoint([3.0, 1.0], [10.0, 4.0], [False, False])  # gaps TC1 7, TC2 3
    b = _checkpoint([3.0, 1.0], [6.0, 8.0], [False, True])  # gaps TC1 3, TC2 7
    c = _checkpoint([5.0, 0.0], [5.0, 0.0], [False, True])  # gaps 0, 0
    assert score_bias([a, b, c]) == {"TC1": 3.0, "TC2": 3.0}
    d = _checkpoint([100.0, 1.0], [50.0, 9.0], [True, False])  # TC1 over-scored by 50
    report = RankingReport([a, d])
    assert report.summary()["score_bias"] == {"TC1": pytest.approx(-21.5), "TC2": 5.5}
    line = report.text().splitlines()[-1]
    assert "27.000" in line and "over-scored TC1 -21.5" in line and "under-scored TC2 +5.5" in line


def test_auc_by_hand():
    assert separation_auc(np.array([3, 2, 1.0]), np.array([False, False, True])) == 1.0
    assert separation_auc(np.array([1, 2, 1.0]), np.array([False, False, True])) == 0.75
    assert np.isnan(separation_auc(np.array([1.0, 2.0]), np.array([False, False])))


def test_rows_round_trip_through_the_csv_form():
    c = _checkpoint([3.0, 2.0], [10.0, 30.0], [True, False], current="TC2")
    back = checkpoints_from_rows(
        [{k: str(v) for k, v in r.items()} for r in RankingReport([c]).rows()]
    )
    assert len(back) == 1 and back[0].candidates == c.candidates and back[0].current == "TC2"
    np.testing.assert_array_equal(back[0].scores, c.scores)
    np.testing.assert_array_equal(back[0].returns, c.returns)
    np.testing.assert_array_equal(back[0].fell, c.fell)
    np.testing.assert_array_equal(np.isnan(back[0].fall_time), np.isnan(c.fall_time))


def _drive(plant, ctrl, traj, k0, k1) -> np.ndarray:
    out = []
    for k in range(k0, k1):
        cmd, vel = ctrl.command(traj.pose[k], traj.vel[k], traj.acc[k])
        r = plant.step(cmd, vel, traj.pose[k + 1], traj.vel[k + 1], traj.acc[k + 1], traj.push[k])
        out.append(np.concatenate([r.joint_pos, r.gyro, r.accel, r.ft.ravel(), plant.truth.com]))
    return np.array(out)


def test_a_restored_plant_and_a_controller_taking_over_repeat_the_trajectory_exactly():
    """Save mid-episode (with impacts and sensor noise), run on; restore twice: bit-identical."""
    rngs = episode_rngs(3)
    with PybulletPlant(PlantConfig(sensor_noise=True)) as plant:
        traj = generate_motion(
            "table9-row4", rngs["platform"], 3.0, 0.005, ImpactConfig(kind="platform")
        )
        targets = MotionTargets(make_motion("double", rngs["plan"], 3.0))
        ctrl = make_controller("TC1", plant.kin, targets)
        ctrl.reset(rngs["controller"])
        first = targets.target(0)
        plant.reset(rngs["sensors"], traj.pose[0], first.theta, first.stance)
        _drive(plant, ctrl, traj, 0, 100)
        snap, state = plant.save(), ctrl.commanded_state()
        ahead = _drive(plant, ctrl, traj, 100, 400)
        for _ in range(2):
            plant.restore(snap)
            other = make_controller("TC1", plant.kin, targets)
            other.take_over(state)
            np.testing.assert_array_equal(_drive(plant, other, traj, 100, 400), ahead)
        plant.discard(snap)
        with pytest.raises(ValueError, match="discarded"):
            plant.restore(snap)


def test_branching_leaves_the_trunk_unchanged_and_its_own_rollout_is_the_trunk():
    """The trunk episode is identical with and without checkpoints, and the rollout of the
    trunk's own controller is the trunk's future: its return is the recorded rewards'."""
    spec = EpisodeSpec("table9-row1", 11, 1.6, None, True, True, "TC1", "double")
    job = RankingJob(spec, None, every=0.5, start=0.5, window=0.3)
    cps, trunk = check_episode(job)
    plain = run_episode(spec)
    for key, value in plain.signals.items():
        np.testing.assert_array_equal(trunk.signals[key], value, err_msg=key)
    assert [c.tick for c in cps] == [100, 200]  # 300 + 60 ticks would pass the end (320)
    assert all(len(c.candidates) == 9 for c in cps)  # the double-stance Table 5 controllers
    gamma = GssModel.load(None).meta["gamma"]  # 0.990: the embedded model's 0.5 s horizon
    for c in cps:
        tc1 = c.candidates.index("TC1")
        rewards = plain.signals["reward"][c.tick + 1 : c.tick + 61]
        assert c.returns[tc1] == pytest.approx(discounted_return(rewards, gamma), rel=1e-12)
        assert not c.fell[tc1]
        assert np.all(np.isfinite(c.scores))
        assert len(set(c.returns.round(9))) > 1  # the other controllers really ran


def test_before_fall_branches_just_before_the_trunk_falls():
    """Checkpoints every 0.2 s back from the fall; the trunk's own rollout falls on time."""
    spec = EpisodeSpec("sim-tilt", 0, 8.0, "platform", True, True, "TE1", "double")
    job = RankingJob(spec, None, every=0.2, window=0.3, before_fall=0.6)
    cps, trunk = check_episode(job)
    # TE1 falls on this seed (at 3.2–4.3 s: the tick depends on the CPU's floating point, as a
    # chaotic fall does); the checkpoints are placed back from wherever it falls.
    fall = trunk.ticks
    assert not trunk.success and 120 < fall < 1600
    assert [c.tick for c in cps] == [fall - 120, fall - 80, fall - 40]  # 40 ticks apart
    for c in cps:
        own = c.candidates.index("TE1")
        expect = (fall - c.tick) * 0.005
        if expect <= 0.3:
            assert c.fell[own] and c.fall_time[own] == pytest.approx(expect)
        else:
            assert not c.fell[own]
    stood = run_episode(dataclasses.replace(spec, controller="TC1", impact=None, duration=1.0))
    assert stood.success
    none = RankingJob(stood.spec, None, before_fall=0.6)
    assert check_episode(none)[0] == []  # a trunk that stands has no fall to look back from


def test_rescoring_refuses_checkpoints_the_trunk_does_not_reach():
    spec = EpisodeSpec("table9-row1", 0, 0.2, None, True, True, "TC1", "double")
    with pytest.raises(ValueError, match="does not reach"):
        rescore([_checkpoint([1.0, 2.0], [3.0, 4.0], [False, False])], spec, None)


@pytest.mark.long
def test_check_ranking_command_writes_its_report(tmp_path, capsys):
    out = tmp_path / "rank"
    argv = ["check-ranking", "--preset", "table9-row1", "--episodes", "1", "--duration", "1.2"]
    argv += ["--every", "0.5", "--window", "0.2", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "checkpoints" in text and "AUC" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["checkpoints"] == 2 and summary["settings"]["trunk"] == "gss"
    assert (out / "ranking.png").stat().st_size > 0
    rows = (out / "ranking.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 9
    states = np.load(out / "states.npz")
    assert states["x"].shape == (2, 113) and list(states["tick"]) == [100, 200]
    two = tmp_path / "two"
    assert main([*argv[:-1], str(two), "--candidates", "TC1,TC2"]) == 0
    assert len((two / "ranking.csv").read_text().splitlines()) == 1 + 2 * 2
    assert main(["check-ranking", "--rescore", str(two), "--out", str(tmp_path / "two2")]) == 0
    assert (tmp_path / "two2" / "ranking.csv").read_text() == (two / "ranking.csv").read_text()
    assert main([*argv[:-1], str(two), "--candidates", "FC1"]) == 2  # no swing foot
    # the same checkpoints rescored by the same model: the rerun trunk reproduces them exactly
    again = tmp_path / "again"
    assert main(["check-ranking", "--rescore", str(out), "--out", str(again)]) == 0
    assert (again / "ranking.csv").read_text() == (out / "ranking.csv").read_text()
    other = GssModel.load(None)
    other.meta["gamma"] = 0.995  # a 1 s horizon: its scores are not comparable with the returns
    other.save(tmp_path / "h1.npz")
    assert main(["check-ranking", str(tmp_path / "h1.npz"), "--rescore", str(out)]) == 2
    assert "same horizon" in capsys.readouterr().err
    assert main(["check-ranking", "--rescore", str(tmp_path), "--out", str(again)]) == 2
    assert main(["check-ranking", "--every", "0", "--out", str(out)]) == 2
    assert main(["check-ranking", str(tmp_path / "missing.npz"), "--out", str(out)]) == 2
