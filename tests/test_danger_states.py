"""Danger states from rollout labels (gss.studies.danger_states): the points read from a headroom
journal, the classifier on problems with a known answer, folds that never see their own seed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gss.studies.danger_states import (
    decision_points,
    design,
    fit_logistic,
    flagged_at_recall,
    out_of_fold_scores,
)
from gss.studies.ranking_report import separation_auc


def _point(tick: int, stands: float, chosen: str = "TC1") -> dict:
    """A decision as the journal records it; "fell" with an alternative's row, as where the
    base fell in some future (K = 8 still)."""
    return {"tick": tick, "base": "TC1", "chosen": chosen, "base_stands": stands,
            "fell": "00000000;11111111"}  # fmt: skip


def test_decision_points_follow_the_base_up_to_the_first_switch():
    x = np.arange(50.0)[:, None] * np.ones((1, 3))
    states = {1: (np.arange(0, 50), x), 2: (np.arange(0, 20), x[:20])}
    results = [
        {"seed": 1, "points": [_point(30, 0.5, "FB1"), _point(10, 1.0), _point(40, 0.0)]},
        {"seed": 2, "points": [_point(5, 0.25), _point(25, 1.0)]},  # 25: past TC1's recording
        {"seed": 3, "points": [_point(5, 0.0)]},  # no recording of seed 3
    ]
    pts = decision_points(results, states)
    assert pts.seed.tolist() == [1, 1, 2] and pts.stands.tolist() == [1.0, 0.5, 0.25]
    assert pts.x[:, 0].tolist() == [10.0, 30.0, 5.0]  # in time order; 40 follows the switch
    assert pts.switched.tolist() == [False, True, False]


def test_the_classifier_finds_a_known_danger_zone_and_not_noise():
    """Danger where the first variable's magnitude is large (a tilt either way): the
    magnitude column makes it linear; a label independent of z scores at chance."""
    rng = np.random.default_rng(3)
    n = 3000
    x = rng.normal(size=(n, 3))
    y = np.abs(x[:, 0]) > 2.0  # about 4.6 %
    groups = np.repeat(np.arange(100), n // 100)
    z = design(x, [0, 1])
    assert z.shape == (n, 4) and np.array_equal(z[:, 2], np.abs(x[:, 0]))
    score = out_of_fold_scores(z, y, groups, folds=5, penalty=1e-3)
    assert separation_auc(-score, y) > 0.97
    noise = rng.random(n) < 0.05
    chance = separation_auc(-out_of_fold_scores(z, noise, groups, 5, 1e-3), noise)
    assert abs(chance - 0.5) < 0.08
    w = fit_logistic((z - z.mean(0)) / z.std(0), y, 1e-3)
    assert np.argmax(np.abs(w[:-1])) == 2  # the magnitude of the first variable
    with pytest.raises(ValueError, match="both classes"):
        fit_logistic(z, np.zeros(n, dtype=bool), 0.01)


def test_a_points_score_never_depends_on_its_own_seeds_labels():
    rng = np.random.default_rng(4)
    z = rng.normal(size=(400, 2))
    y = z[:, 0] + 0.5 * rng.normal(size=400) > 1.0
    groups = np.repeat(np.arange(20), 20)
    a = out_of_fold_scores(z, y, groups, 4, 0.01, seed=7)
    flipped = y.copy()
    flipped[groups == 3] = ~flipped[groups == 3]
    b = out_of_fold_scores(z, flipped, groups, 4, 0.01, seed=7)
    assert np.array_equal(a[groups == 3], b[groups == 3])
    assert not np.array_equal(a, b)  # the other folds did learn from group 3


def test_safe_points_flagged_at_half_recall_as_by_hand():
    score = np.array([5.0, 4.0, 3.0, 2.0, 1.0, 0.0])
    y = np.array([True, False, False, True, False, True])
    assert flagged_at_recall(score, y) == 2  # ⌈1.5⌉ = 2 danger points: threshold 2.0
    assert flagged_at_recall(score, y, recall=0.3) == 0  # one: threshold 5.0


def test_the_study_runs_on_recordings_and_a_journal(tmp_path, capsys):
    from gss.cli import main as gss
    from gss.studies.danger_states import main

    out = tmp_path / "tc1"
    assert gss(["generate", "--motion", "double", "--controller", "TC1", "--preset",
                "table9-row1", "--episodes", "2", "--switching", "0", "--duration", "1",
                "--seed", "0", "--workers", "1", "--out", str(out)]) == 0  # fmt: skip
    capsys.readouterr()
    journal = tmp_path / "hr" / "episodes.jsonl"
    journal.parent.mkdir()
    recs = [
        {
            "key": f"k{s}",
            "ok": True,
            "result": {
                "seed": s,
                "base_success": True,
                "points": [
                    _point(t, float(k % 2), "TB1" if (s, t) == (1, 180) else "TC1")
                    for k, t in enumerate(range(0, 200, 20))
                ],
            },
        }  # fmt: skip
        for s in (0, 1)
    ]
    journal.write_text("\n".join(json.dumps(r) for r in recs) + "\n", encoding="utf-8")
    argv = [str(out), "--journal", str(journal.parent), "--folds", "2", "--variables"]
    assert main(argv + ["platform.th1,com.z"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("20 decision points on 2 seeds; danger (the base stands in ≤ 2 of 8")
    assert lines[0].endswith("10 on 2 seeds; the policy switched at 1 (0 danger)")
    assert lines[1].startswith("over platform.th1, com.z (and their magnitudes): out-of-fold AUC")
    assert lines[2].startswith("the policy's switch states, share of points scored below them: 1 ")
    with pytest.raises(SystemExit):
        main(argv + ["platform.nothing"])
    assert "unknown variables ['platform.nothing']" in capsys.readouterr().err
    assert main(argv + ["all"]) == 0
    assert (
        capsys.readouterr()
        .out.splitlines()[1]
        .startswith("over all 113 variables (and their magnitudes): out-of-fold AUC")
    )
    with pytest.raises(SystemExit):
        main([str(out / "nothing-here"), "--journal", str(journal)])
    assert "nothing-here: no such recording or folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(out), "--journal", str(tmp_path / "nowhere")])
    assert "no headroom journal there" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(argv + ["all", "--switch-to", "TB1"])  # the run's settings are not there yet
    assert "needs the headroom run's summary.json" in capsys.readouterr().err
    settings = {"controller": "TC1", "motion": "double", "preset": "table9-row1",
                "impact": "none", "duration": 1.0, "every": 0.1, "start": 0.1, "window": 0.05,
                "horizon": 0.2}  # fmt: skip
    (journal.parent / "summary.json").write_text(json.dumps({"settings": settings}))
    switch = ["--switch-to", "TB1", "--top", "1.0", "--workers", "1"]
    assert main(argv + ["platform.th1,com.z"] + switch) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("switcher to TB1 at the top 100%: 2/2 against TC1's 2/2, +0.0 points")
    assert "(0 won, 0 lost, McNemar p = 1); " in last and last.endswith(" on 2 seeds")
    with pytest.raises(SystemExit):
        main(argv + ["all", "--switch-to", "XX1"])
    assert "--switch-to XX1: not a Table 5 controller" in capsys.readouterr().err


def test_the_switcher_hands_over_at_the_decision_ticks_it_flags_and_back_after_the_window():
    """A threshold of -inf flags every decision (every 0.1 s from 0.1 s, each with a 0.2 s
    rollout's room before the end), +inf none, and then the episode is the base's own."""
    from gss.episode.spec import EpisodeSpec
    from gss.studies.danger_states import SwitcherJob, run_switcher
    from gss.studies.headroom import HeadroomJob

    spec = EpisodeSpec(preset="table9-row1", seed=3, duration=1.0, controller="TC1")
    job = HeadroomJob(spec, (), every=0.1, start=0.1, window=0.05, horizon=0.2)
    zeros = np.zeros(2 * 113)

    def run(threshold: float) -> dict:
        sj = SwitcherJob(job, "TB1", tuple(range(113)), zeros, zeros + 1, np.zeros(227), threshold)
        return run_switcher(sj)

    always, never = run(-np.inf), run(np.inf)
    assert always["switches"] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    assert never["switches"] == [] and never["success"] and always["success"]
