"""`gss evaluate`: cells, Wilson intervals, not-applicable cells, files written."""

from __future__ import annotations

import csv
import json

import pytest

from gss.cli import main
from gss.studies.evaluate import expand, wilson


def test_wilson_interval_known_values():
    lo, hi = wilson(8, 10)  # Wilson 95% for 8/10: 0.490 – 0.943
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)


def test_expand_checks_names():
    assert expand("TC1, TB2", [], "controller") == ["TC1", "TB2"]
    assert len(expand("all", ["a", "b"], "motion")) == 2
    with pytest.raises(ValueError):
        expand("XX9", [], "controller")
    with pytest.raises(ValueError):
        expand("nope", ["double"], "motion")


def test_evaluate_writes_summary_csv_and_marks_cells_that_do_not_apply(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(
        [
            "evaluate",
            "--controller",
            "fixed,TB2,FB1",
            "--motion",
            "double",
            "--preset",
            "table9-row4",
            "--episodes",
            "2",
            "--duration",
            "4",
            "--workers",
            "2",
            "--no-noise",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "best (max)" in printed and "n/a" in printed
    summary = json.loads((out / "summary.json").read_text())["cells"]
    by_ctrl = {c["controller"]: c for c in summary}
    assert by_ctrl["FB1"]["applies"] is False and by_ctrl["FB1"]["episodes"] == 0
    for name in ("fixed", "TB2"):
        cell = by_ctrl[name]
        assert cell["episodes"] == 2 and 0 <= cell["successes"] <= 2
        lo, hi = cell["ci95"]
        assert 0 <= lo <= cell["success_rate"] <= hi <= 1
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == 4
    assert {r["seed"] for r in rows} == {"1000", "1001"}  # the same seeds for every controller
    fixed = [r for r in rows if r["controller"] == "fixed"]
    # the stiff robot cannot hold a ±20° fast tilt for 4 s: a real failure, with its time
    assert any(r["success"] == "False" and float(r["failure_time"]) > 0 for r in fixed)
    # a stance without a step has no touchdown to time, in the rows and in the cell
    assert all(r["touchdown_delay_s"] == "" for r in rows)
    assert by_ctrl["TB2"]["touchdown_delay_s"] is None


def test_impact_only_runs_just_the_impact_cells(tmp_path):
    from gss.studies.evaluate import impact_cells

    assert impact_cells(False, False, "platform") == [None]
    assert impact_cells(True, False, "push") == [None, "push"]
    assert impact_cells(False, True, "platform") == impact_cells(True, True, "platform")
    assert impact_cells(False, True, "push") == ["push"]
    out = tmp_path / "ev"
    args = ["evaluate", "--controller", "fixed", "--episodes", "1", "--duration", "0.5"]
    assert main([*args, "--impact-only", "--workers", "1", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert [r["impact"] for r in rows] == ["platform"]


def test_evaluate_rejects_bad_arguments(tmp_path):
    assert main(["evaluate", "--controller", "ZZ1", "--out", str(tmp_path)]) == 2
    assert main(["evaluate", "--episodes", "0", "--out", str(tmp_path)]) == 2


def _row(ctrl: str, seed: int, ok: bool) -> dict:
    """One episodes.csv row of a double-stance cell on preset "p"."""
    return {
        "controller": ctrl,
        "motion": "double",
        "preset": "p",
        "impact": "none",
        "seed": seed,
        "success": ok,
    }


def test_oracle_counts_seeds_some_controller_survived():
    from gss.studies.evaluate import oracle_cells

    rows = [
        _row("TC1", 1, True),
        _row("TB2", 1, False),
        _row("TC1", 2, False),
        _row("TB2", 2, True),
        _row("TC1", 3, False),
        _row("TB2", 3, False),
        _row("gss", 3, True),
    ]
    (o,) = oracle_cells(rows)
    assert (o["episodes"], o["successes"], o["controllers"]) == (3, 2, 2)  # gss is not counted
    assert o["ci95"][0] < 2 / 3 < o["ci95"][1]
    assert oracle_cells([_row("TC1", 1, True)]) == []  # one controller: no oracle


def test_paired_comparison_against_the_best_controller_by_hand():
    from gss.studies.evaluate import paired_cells, paired_table

    tc1 = [True, True, True, False, False, True]  # the best: 4/6
    tb2 = [False, True, False, True, False, False]  # 2/6
    gss = [True, False, True, True, True, True]  # 5/6: 2 won, 1 lost against TC1
    rows = [
        _row(c, s, ok)
        for c, v in (("TC1", tc1), ("TB2", tb2), ("gss", gss))
        for s, ok in enumerate(v)
    ]
    got = {p["controller"]: p for p in paired_cells(rows)}
    assert set(got) == {"gss", "oracle"}
    g = got["gss"]
    assert (g["against"], g["episodes"], g["won"], g["lost"]) == ("TC1", 6, 2, 1)
    assert g["difference"] == pytest.approx(1 / 6) and g["p_value"] == pytest.approx(1.0)
    o = got["oracle"]  # seeds some Table 5 controller survived: 5 of 6, one won, none lost
    assert (o["won"], o["lost"], o["difference"]) == (1, 0, pytest.approx(1 / 6))
    assert "gss − TC1 +16.7 points" in paired_table(list(got.values()))
    assert paired_cells([_row("gss", 0, True)]) == [] and paired_table([]) == ""


def test_a_tie_for_the_best_goes_to_the_first_controller_listed_and_is_named():
    from gss.studies.evaluate import paired_cells, paired_table

    rows = [
        _row(c, s, ok)
        for c, v in (("TC1", [True, True]), ("TE1", [True, True]), ("TB1", [True, False]))
        for s, ok in enumerate(v)
    ] + [_row("gss", s, True) for s in range(2)]
    got = {p["controller"]: p for p in paired_cells(rows)}
    assert got["gss"]["against"] == "TC1" and got["gss"]["tied"] == ["TE1"]
    assert paired_table([got["gss"]]).endswith("McNemar p = 1); TC1 ties with TE1")
    by_order = {p["controller"]: p for p in paired_cells(rows, order=["TE1", "gss", "TC1"])}
    assert by_order["gss"]["against"] == "TE1" and by_order["gss"]["tied"] == ["TC1"]
    untied = paired_cells([r for r in rows if r["controller"] != "TE1"])
    assert untied[0]["tied"] == [] and "ties" not in paired_table(untied)


def test_oracle_is_known_where_some_controller_stood_or_every_one_ran():
    from gss.studies.evaluate import oracle_cells, oracle_outcomes, paired_cells

    # TC1 stood on 0 and 1; the others ran only on its falls (2, 3), as --screen runs them
    by_ctrl = {"TC1": {0: True, 1: True, 2: False, 3: False}, "TB2": {2: True, 3: False}}
    assert oracle_outcomes({**by_ctrl, "TE1": {2: False, 3: False}}) == {
        0: True,
        1: True,
        2: True,
        3: False,
    }
    assert oracle_outcomes({"TC1": by_ctrl["TC1"]}) is None  # one controller: no oracle
    # a fall nobody else ran (3) leaves the oracle unknown, not a failure
    assert oracle_outcomes({"TC1": by_ctrl["TC1"], "TB2": {2: True}}) is None
    rows = [_row(c, s, ok) for c, v in by_ctrl.items() for s, ok in v.items()]
    rows += [_row("gss", s, True) for s in range(4)]
    (o,) = oracle_cells(rows)
    assert (o["episodes"], o["successes"], o["controllers"]) == (4, 3, 2)
    got = {p["controller"]: p for p in paired_cells(rows)}
    # TB2 stood on 1 of its 2 seeds (50 %) against TC1's 2 of 4: the best is of the
    # controllers that ran every seed, and the oracle is paired on all four
    assert got["gss"]["against"] == "TC1" and got["gss"]["tied"] == []
    assert (got["oracle"]["episodes"], got["oracle"]["won"], got["oracle"]["lost"]) == (4, 1, 0)


def test_screen_runs_the_others_on_its_falls_and_completes_those_that_could_beat_it(
    tmp_path, capsys
):
    out = tmp_path / "ev"
    args = ["evaluate", "--motion", "single", "--impact-only", "--episodes", "2"]
    args += ["--duration", "3", "--workers", "2", "--out", str(out)]
    assert main([*args, "--controller", "TC1,FC1,TB1", "--screen", "TC1"]) == 0
    assert "of TC1's falls" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    seeds = {
        c: {r["seed"]: r["success"] == "True" for r in rows if r["controller"] == c}
        for c in ("TC1", "FC1", "TB1")
    }
    fell = {s for s, ok in seeds["TC1"].items() if not ok}
    assert len(fell) == 1  # this setting has both: a seed TC1 falls on, one it stands on
    assert set(seeds["TB1"]) == fell and not any(seeds["TB1"].values())  # rescued nothing
    # FC1 stood on TC1's fall, so it could beat TC1: it ran on every seed
    assert len(seeds["FC1"]) == 2 and all(seeds["FC1"][s] for s in fell)
    summary = json.loads((out / "summary.json").read_text())
    cell = {c["controller"]: c for c in summary["cells"]}
    assert cell["TB1"]["only_falls_of"] == "TC1" and cell["TB1"]["episodes"] == 1
    assert "only_falls_of" not in cell["FC1"] and cell["FC1"]["episodes"] == 2
    (o,) = summary["oracle"]
    stood = {s for c in seeds for s, ok in seeds[c].items() if ok}
    assert (o["episodes"], o["successes"]) == (2, len(stood))
    for bad in ("gss", "TB3"):  # not a Table 5 controller; not among those evaluated
        assert main([*args, "--controller", "TC1,TB1,gss", "--screen", bad]) == 2


def test_screen_completes_the_controllers_that_could_beat_the_best_highest_bound_first():
    from gss.studies.evaluate import Cell, next_contender

    # TC1 stands on 0 and 1 and falls on 2, 3, 4; on those falls TB2 stands on two, TE1 on one
    rows = [_row("TC1", s, s < 2) for s in range(5)]
    rows += [_row("TB2", s, s in (2, 3)) for s in (2, 3, 4)]
    rows += [_row("TE1", s, s == 2) for s in (2, 3, 4)]
    rows += [_row("TC2", s, False) for s in (2, 3, 4)]
    cells = [Cell(c, "double", "p", None) for c in ("TB2", "TE1", "TC2")]
    first = next_contender(rows, "TC1", cells, [])
    assert first == cells[0]  # at most 2 + 2 = 4 seeds: the highest bound above TC1's 2
    # TB2 on the other seeds: 3 in all; TE1 can reach 3 at most, a tie: the best is known
    done = rows + [_row("TB2", 0, True), _row("TB2", 1, False)]
    assert next_contender(done, "TC1", cells, [first]) is None
    # had TB2 stood on neither, TE1's 3 would be above the best (2) and run next
    worse = rows + [_row("TB2", 0, False), _row("TB2", 1, False)]
    assert next_contender(worse, "TC1", cells, [first]) == cells[1]
    assert next_contender(rows, "TC1", [cells[2]], []) is None  # TC2 rescued nothing


def test_a_screen_that_never_fell_still_gives_the_oracle():
    from gss.studies.evaluate import oracle_cells, paired_cells

    rows = [_row("TC1", s, True) for s in range(3)] + [_row("gss", s, s > 0) for s in range(3)]
    assert oracle_cells(rows) == []  # one controller ran: no oracle
    unrun = [("TB2", "double", "p", "none"), ("TB2", "single", "p", "none")]
    (o,) = oracle_cells(rows, unrun)  # TB2 was to run on TC1's falls, and there were none
    assert (o["episodes"], o["successes"], o["controllers"]) == (3, 3, 2)
    got = {p["controller"]: p for p in paired_cells(rows, unrun=unrun)}
    assert got["oracle"]["against"] == "TC1" and got["oracle"]["difference"] == 0
    assert (got["gss"]["won"], got["gss"]["lost"]) == (0, 1)


def _script_outcomes(monkeypatch, ev, stands) -> list[tuple[str, int]]:
    """Replace the episode pool with scripted outcomes (`stands[controller](seed)`); returns
    the (controller, seed) list of the episodes asked for, in order."""
    ran: list[tuple[str, int]] = []

    def fake_run_tasks(tasks, fn, workers, journal, desc, address=None):
        for t in tasks:
            sp = t.arg.spec
            ran.append((sp.controller, sp.seed))
            row = {**_row(sp.controller, sp.seed, stands[sp.controller](sp.seed))}
            row.update(motion=sp.motion, preset=sp.preset, impact=sp.impact, torque_p99="")
            yield {"key": t.key, "ok": True, "result": row}

    monkeypatch.setattr(ev, "run_tasks", fake_run_tasks)
    return ran


def test_a_contender_stops_once_it_could_at_most_tie_the_best(monkeypatch, tmp_path):
    """The --screen loop on scripted outcomes: TB2 stands on all four of TC1's falls, so it
    could beat TC1's 36 of 40 and runs on the rest in chunks; after its first chunk (four
    falls) it could reach 36 at most, a tie, so it stops there and is marked so."""
    from gss.studies import evaluate as ev

    tc1_falls = {0, 10, 20, 30}
    stands = {"TC1": lambda s: s not in tc1_falls, "TB2": lambda s: s in tc1_falls or s > 8}
    ran = _script_outcomes(monkeypatch, ev, stands)
    cells = [ev.Cell(c, "double", "sim-tilt", None) for c in ("TC1", "TB2")]
    summary = ev.evaluate(cells, 40, 0, 1.0, tmp_path, workers=1, screen="TC1")
    tb2 = [s for c, s in ran if c == "TB2"]
    assert tb2[:4] == sorted(tc1_falls) and tb2[4:] == [1, 2, 3, 4]  # falls, then one chunk
    cell = {c["controller"]: c for c in summary}["TB2"]
    assert (cell["only_falls_of"], cell["at_most"], cell["episodes"]) == ("TC1", 36, 8)
    assert ev.screened_text(cell) == "at most 36 (stopped after 8 seeds)"
    assert ev.next_contender([], "TC1", cells[1:], [], stopped=cells[1:]) is None


def test_a_contender_that_ties_on_its_last_seed_is_complete_not_stopped(monkeypatch, tmp_path):
    """Run to the end, a contender that only ties is a full cell (tied, not `at_most`)."""
    from gss.studies import evaluate as ev

    stands = {"TC1": lambda s: s != 0, "TB2": lambda s: s != 11}
    ran = _script_outcomes(monkeypatch, ev, stands)
    cells = [ev.Cell(c, "double", "sim-tilt", None) for c in ("TC1", "TB2")]
    summary = ev.evaluate(cells, 12, 0, 1.0, tmp_path, workers=1, screen="TC1")
    assert sorted(s for c, s in ran if c == "TB2") == list(range(12))
    cell = {c["controller"]: c for c in summary}["TB2"]
    assert "only_falls_of" not in cell and "at_most" not in cell
    assert (cell["successes"], cell["episodes"]) == (11, 12)
