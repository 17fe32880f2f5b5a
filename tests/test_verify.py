"""`gss verify` and the compact traces behind the report: windows, labels, layout, seeds."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from gss.cli import main
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.studies.traces import (
    Trace,
    episode_trace,
    load_trace,
    map_samples,
    save_trace,
    survives,
    windows,
)
from gss.studies.verify import (
    SECTION_6_2_PRESETS,
    VerifyConfig,
    check_disjoint,
    experiment_counts,
)
from gss.timeline import platform_start


def _trace(t_end: float, failure_time: float | None, dt: float = 0.02) -> Trace:
    t = np.arange(0.0, t_end + 1e-9, dt)
    n = len(t)
    platform = np.c_[t, -t, 10 * t, -10 * t].astype(np.float32)  # a state that names its time
    return Trace(
        meta={"trace_version": 1, "failure_time": failure_time, "success": failure_time is None},
        t=t,
        zmp_support=np.zeros((n, 2), np.float32),
        support_extent=np.tile(np.float32([-0.1, 0.1, -0.05, 0.05]), (n, 1)),
        support_margin=np.full(n, 0.05, np.float32),
        flip=np.zeros((n, 2), np.float32),
        platform=platform,
        joint_pos=np.zeros((n, 12), np.float32),
        active=np.zeros((n, 35), np.int8),
        level=np.zeros((n, 35), np.int8),
        stance=np.zeros(n, np.int8),
    )


def test_windows_of_a_survivor_are_all_stable_and_end_at_their_ends():
    rows = windows(_trace(12.0, None), 3.0)
    assert [r["window"] for r in rows] == [0, 1, 2, 3]
    assert all(r["stable"] for r in rows)
    assert [r["t1"] for r in rows] == [3.0, 6.0, 9.0, 12.0]
    # The phase-space point is the platform state at each window's end.
    assert [round(r["theta_p1"], 3) for r in rows] == [3.0, 6.0, 9.0, 12.0]
    assert rows[0]["dtheta_p2"] == pytest.approx(-30.0, abs=1e-3)


def test_a_fall_makes_its_window_unstable_and_ends_the_count():
    rows = windows(_trace(4.5, 4.5), 3.0)  # the episode stops at its fall
    assert [(r["window"], r["stable"]) for r in rows] == [(0, True), (1, False)]
    assert rows[1]["theta_p1"] == pytest.approx(4.5, abs=0.02)  # the state at the fall
    exactly = windows(_trace(6.0, 6.0), 3.0)  # a fall on a window's last instant is inside it
    assert [r["stable"] for r in exactly] == [True, False]
    early = windows(_trace(0.4, 0.4), 3.0)
    assert [r["stable"] for r in early] == [False]


def test_survival_labels_look_ahead_by_the_horizon():
    tr = _trace(5.0, 5.0)
    lab = survives(tr, 1.0)
    assert lab[tr.t < 3.99].all() and not lab[tr.t > 4.01].any()
    assert survives(_trace(5.0, None), 1.0).all()


def test_trace_of_a_real_episode_round_trips_and_keeps_the_fall(tmp_path):
    res = run_episode(EpisodeSpec("table9-row4", 3, 1.5, None, False, True, "fixed", "double"))
    tr = episode_trace(res)
    assert tr.t[-1] == pytest.approx(res.signals["t"][-1])  # the last tick is always kept
    assert np.allclose(tr.t[:5], res.signals["t"][:20:4])
    np.testing.assert_allclose(
        tr.platform[:, :2], res.signals["platform_pose"][::4, 3:5], atol=1e-6
    )
    # The support-frame ZMP lies within the zone's extent wherever the ZMP is inside the zone.
    inside = tr.support_margin > 0.002
    assert inside.any()
    z, e = tr.zmp_support[inside], tr.support_extent[inside]
    assert (
        (z[:, 0] > e[:, 0]) & (z[:, 0] < e[:, 1]) & (z[:, 1] > e[:, 2]) & (z[:, 1] < e[:, 3])
    ).all()
    # Double stance: the zone spans both soles, wider than long.
    assert (e[:, 3] - e[:, 2] > e[:, 1] - e[:, 0]).all()
    path = save_trace(tmp_path / "a" / "episode_000003.npz", tr)
    back = load_trace(path)
    assert back.meta["controller"] == "fixed" and back.meta["seed"] == 3
    for name in Trace.ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))


def test_a_truncated_trace_is_named_in_the_error(tmp_path):
    path = save_trace(tmp_path / "t.npz", _trace(1.0, None))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="t.npz"):
        load_trace(path)
    path.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ValueError, match="t.npz.*not an npz archive"):
        load_trace(path)


def test_verification_seeds_must_avoid_the_training_seeds():
    cfg = VerifyConfig(episodes=10, seed=50, experiment_episodes=5, experiment_seed=500)
    with pytest.raises(ValueError, match="50…59"):
        check_disjoint(cfg, list(range(60)))
    with pytest.raises(ValueError, match="experiment|500"):
        check_disjoint(cfg, [502])
    assert "disjoint" in check_disjoint(cfg, list(range(50)))
    assert "not checked" in check_disjoint(cfg, None)


def test_bad_verify_settings_are_refused():
    with pytest.raises(ValueError):
        VerifyConfig(motions=["hopping"]).validate()
    with pytest.raises(ValueError):
        VerifyConfig(controllers=["TC9"]).validate()
    with pytest.raises(ValueError):
        VerifyConfig(window=5.0, experiment_duration=3.0).validate()


def test_verify_runs_both_protocols_and_a_second_run_runs_nothing(tmp_path, capsys):
    """The short form of the next test (which covers single stance and a foot family too)."""
    out = tmp_path / "run"
    args = ["verify", "--motion", "double", "--controller", "TB2", "--episodes", "1"]
    args += ["--duration", "0.5", "--seed", "1000", "--workers", "1", "--window", "0.5"]
    args += ["--experiment-episodes", "1", "--experiment-duration", "1.0", "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "Simulation (Table 8)" in printed and "Section 6.2" in printed
    with (out / "simulation" / "episodes.csv").open() as fh:
        sim = list(csv.DictReader(fh))
    assert {(r["controller"], r["impact"]) for r in sim} == {
        (c, i) for c in ("gss", "TB2", "fixed") for i in ("none", "platform")
    }
    with (out / "experiment" / "windows.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) >= 3 * 1  # one episode per controller, ≥ 1 window
    before = (out / "simulation" / "episodes.jsonl").read_text()
    assert main(args) == 0
    assert (out / "simulation" / "episodes.jsonl").read_text() == before


@pytest.mark.slow  # about a minute: both stances, a foot family, every recorded file
def test_verify_runs_both_protocols_into_one_directory_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["verify", "--motion", "double,single", "--controller", "TB2,FB1"]
    args += ["--episodes", "1", "--duration", "1.0", "--seed", "1000", "--workers", "2"]
    args += ["--experiment-episodes", "1", "--experiment-duration", "2.0", "--window", "1.0"]
    args += ["--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "Simulation (Table 8)" in printed and "Section 6.2" in printed
    info = json.loads((out / "verify.json").read_text())
    assert info["simulation"]["controllers"] == ["gss", "TB2", "FB1", "fixed"]
    assert info["experiment"]["presets"] == {
        m: SECTION_6_2_PRESETS[m] for m in ("double", "single")
    }
    # Simulation: gss, TB2 and the stiff baseline on both motions, FB1 only where a foot swings;
    # × 2 impacts.
    with (out / "simulation" / "episodes.csv").open() as fh:
        sim = list(csv.DictReader(fh))
    cells = {(r["controller"], r["motion"], r["impact"]) for r in sim}
    assert len(sim) == 14 and ("FB1", "double", "none") not in cells
    summary = json.loads((out / "simulation" / "summary.json").read_text())
    assert all(o["controllers"] == 2 for o in summary["oracle"] if o["motion"] == "single")
    assert {r["preset"] for r in sim} == {"sim-tilt"}
    for r in sim:
        path = out / "simulation/traces" / r["motion"] / r["impact"] / r["controller"]
        tr = load_trace(path / f"episode_{int(r['seed']):06d}.npz")
        assert tr.meta["success"] == (r["success"] == "True")
    # Full recordings only for the learned stabilizer's first seed.
    assert info["recorded"] and all("/gss/" in p for p in info["recorded"])
    assert len([p for p in info["recorded"] if p.startswith("simulation/")]) == 4
    # Experiment: each motion on its Table 9 row, cut into 1 s windows.
    with (out / "experiment" / "episodes.csv").open() as fh:
        exp = list(csv.DictReader(fh))
    assert {(r["motion"], r["preset"]) for r in exp} == {
        ("double", "table9-row4"),
        ("single", "table9-row2"),
    }
    with (out / "experiment" / "windows.csv").open() as fh:
        wins = list(csv.DictReader(fh))
    for r in exp:
        mine = [w for w in wins if (w["controller"], w["motion"]) == (r["controller"], r["motion"])]
        if r["success"] == "True":  # single-leg episodes also cover the still lead-in
            n_windows = round((2.0 + platform_start(r["motion"])) / 1.0)
            assert [w["stable"] for w in mine] == ["True"] * n_windows
        else:
            ft = float(r["failure_time"])
            assert len(mine) == math.ceil(ft) and mine[-1]["stable"] == "False"
    counts = experiment_counts(out)
    assert sum(c["episodes"] for c in counts) == len(exp)
    assert sum(c["windows"] for c in counts) == len(wins)
    # A second run finds everything journaled and runs nothing again.
    before = (out / "simulation" / "episodes.jsonl").read_text()
    assert main(args) == 0
    assert (out / "simulation" / "episodes.jsonl").read_text() == before


def test_map_samples_keep_known_outcomes_of_the_motions_own_stance():
    tr = _trace(10.0, None)
    tr.meta["duration"] = 10.0
    tr.stance[:] = 2
    tr.stance[tr.t < 2.0] = 0  # a double-stance start before the lift-off
    use = map_samples(tr, 3.0)
    assert not use[tr.t < 1.99].any()  # other stance
    assert not use[tr.t > 7.01].any()  # a survivor's last 3 s: outcome unknown
    assert use[(tr.t > 2.01) & (tr.t < 6.99)].all()
    fell = _trace(5.0, 5.0)  # a fall: every sample's outcome is known
    assert map_samples(fell, 3.0).all()
