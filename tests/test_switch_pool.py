"""Switching episodes restricted to a pool of families (data whose values do not learn only from
the falls of controllers that cannot hold the motion)."""

from pathlib import Path

import numpy as np
import pytest

from gss.control.switching import SwitchingController, check_pool, parse_switch, switch_candidates
from gss.control.targets import motion_targets
from gss.episode.factory import make_controller
from gss.studies.generate import plan

Z6 = np.zeros(6)


def test_a_pool_expands_families_to_their_levels_in_table_5_order():
    assert check_pool("TB+TC1") == ("TC1", "TB1", "TB2", "TB3")
    assert check_pool("TC+TC2") == ("TC1", "TC2", "TC3")  # no repeats
    for bad in ("XX", "TC+", "tc", "TC4", "track1"):
        with pytest.raises(ValueError, match="neither a Table 5 family"):
            check_pool(bad)


def test_switch_names_carry_a_pool_and_a_dither_in_either_order():
    expected = {"pool": ("TC1", "TC2", "TC3", "TB1"), "dither": 0.1}
    assert parse_switch("switch?pool=TC+TB1&dither=0.1") == expected
    assert parse_switch("switch?dither=0.1&pool=TC+TB1") == expected
    with pytest.raises(ValueError, match="dither, pool"):
        parse_switch("switch?pol=TC")


def test_the_pool_keeps_only_what_applies_to_the_motion():
    assert switch_candidates("double", check_pool("TC+FC")) == ["TC1", "TC2", "TC3"]
    assert switch_candidates("single", check_pool("FC1+TB3")) == ["FC1", "TB3"]
    assert len(switch_candidates("single")) == 18  # no pool: every Table 5 controller
    with pytest.raises(ValueError, match="no controller of the pool FC1\\+FE1 applies to double"):
        switch_candidates("double", check_pool("FC1+FE1"))


def test_a_pooled_episode_switches_among_the_pool_only():
    targets = motion_targets("single", duration=6.0)

    def history(name: str, seed: int) -> list[str]:
        ctrl = make_controller(name, motion=targets)
        assert isinstance(ctrl, SwitchingController)
        ctrl.mean_hold, ctrl.min_hold = 0.1, 0.05
        ctrl.reset(np.random.default_rng(seed))
        for _ in range(600):
            ctrl.command(Z6, Z6, Z6)
        return [c for _, c in ctrl.history]

    pooled = history("switch?pool=TC+TB", 3)
    assert len(pooled) > 20 and set(pooled) == {"TC1", "TC2", "TC3", "TB1", "TB2", "TB3"}
    assert pooled == history("switch?pool=TC+TB", 3)  # seeded
    free = history("switch", 3)
    assert {c[:2] for c in free} >= {"FC", "FE", "FB"}  # without a pool the foot families too


def test_generate_files_pooled_episodes_under_their_own_name_and_checks_the_pool_first():
    jobs = plan(Path("out"), ["single"], [None], "sim-tilt", 0, 2, 0, 1.0, dither=0.1, pool="TC+TB")
    assert [j.spec.controller for j in jobs] == ["switch?pool=TC+TB&dither=0.1"] * 2
    assert {j.out_dir for j in jobs} == {
        Path("out/sim-tilt/single/none/switch-poolTC+TB-dither0.1")
    }
    with pytest.raises(ValueError, match="applies to double"):
        plan(Path("out"), ["single", "double"], [None], "sim-tilt", 0, 1, 0, 1.0, pool="FC")
    with pytest.raises(ValueError, match="neither a Table 5 family"):
        plan(Path("out"), ["single"], [None], "sim-tilt", 0, 1, 0, 1.0, pool="XY")


def test_generate_impact_only_records_only_the_cells_with_impacts(tmp_path):
    from gss.cli import main

    args = ["generate", "--motion", "double", "--controller", "TC1", "--episodes", "1"]
    args += ["--switching", "0", "--duration", "0.05", "--workers", "1", "--out", str(tmp_path)]
    assert main([*args, "--impact-only"]) == 0
    assert [p.name for p in (tmp_path / "sim-tilt" / "double").iterdir()] == ["platform"]
