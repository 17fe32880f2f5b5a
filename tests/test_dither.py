"""Dithered switching episodes (data for an identifiable joint mapping)."""

from pathlib import Path

import numpy as np
import pytest

from gss.catalog import applies
from gss.control.actions import JOINT, N_ACTIONS
from gss.control.control_law import COND_MAX
from gss.control.switching import DITHER_SCALE, SwitchingController, parse_switch
from gss.control.targets import motion_targets
from gss.episode.factory import make_controller
from gss.studies.generate import plan

Z6 = np.zeros(6)


def test_switch_names_parse_and_bad_dither_is_refused():
    assert parse_switch("switch") == {}
    assert parse_switch("switch?dither=0.1") == {"dither": 0.1}
    assert applies("switch?dither=0.1", "stepping")
    for bad in ("switch?dither=x", "switch?gain=1"):
        with pytest.raises(ValueError, match="dither"):
            parse_switch(bad)
    for bad in ("switch?dither=-1", "switch?dither=nan", "switch?dither=inf"):
        with pytest.raises(ValueError, match="dither must be a finite number"):
            make_controller(bad, motion=motion_targets("double", duration=1.0))


def _tc1(name: str, seed: int = 4) -> SwitchingController:
    ctrl = make_controller(name, motion=motion_targets("double", duration=1.0))
    assert isinstance(ctrl, SwitchingController)
    ctrl.reset(np.random.default_rng(seed))
    ctrl.switch("TC1")
    ctrl._next_switch = 10**9  # hold TC1 so both controllers act alike
    return ctrl


def test_dither_moves_only_the_selected_actions_targets_and_the_law_still_realises_them():
    plain, dithered = _tc1("switch"), _tc1("switch?dither=0.1")
    assert dithered.dither == 0.1 and plain.dither == 0.0
    plain.command(Z6, Z6, Z6)
    dithered.command(Z6, Z6, Z6)
    sel = dithered.last.active > 0
    diff = dithered.last.q - plain.last.q
    assert np.all(diff[~sel] == 0) and np.all(diff[JOINT] == 0)
    moved = sel & (DITHER_SCALE > 0)
    assert np.all(diff[moved] != 0)
    assert np.all(np.abs(diff[moved]) < 6 * 0.1 * DITHER_SCALE[moved])  # 6σ
    st, rec = dithered.state, dithered.last
    assert rec.cond <= COND_MAX and not rec.rejected
    realised = st.B[sel] @ rec.ddtheta + st.offset[sel]
    assert realised == pytest.approx(rec.q[sel], abs=1e-6)


def test_dithered_episodes_are_reproducible_and_differ_from_undithered_ones():
    def run(name: str, seed: int) -> np.ndarray:
        ctrl = make_controller(name, motion=motion_targets("single", duration=1.0))
        ctrl.reset(np.random.default_rng(seed))
        return np.array([ctrl.command(Z6, Z6, Z6)[0] for _ in range(60)])

    a, b = run("switch?dither=0.1", 7), run("switch?dither=0.1", 7)
    assert np.array_equal(a, b)
    assert not np.allclose(a, run("switch?dither=0.1", 8))
    assert not np.allclose(a, run("switch", 7))
    assert len(DITHER_SCALE) == N_ACTIONS


def test_generate_files_dithered_switching_episodes_under_a_path_safe_name():
    jobs = plan(Path("out"), ["double"], [None], "sim-tilt", 0, 2, 0, 1.0, dither=0.1)
    assert [j.spec.controller for j in jobs] == ["switch?dither=0.1"] * 2
    assert {j.out_dir for j in jobs} == {Path("out/sim-tilt/double/none/switch-dither0.1")}
    assert plan(Path("out"), ["double"], [None], "sim-tilt", 0, 1, 0, 1.0)[0].spec.controller == (
        "switch"
    )
    with pytest.raises(ValueError, match="dither"):
        plan(Path("out"), ["double"], [None], "sim-tilt", 0, 1, 0, 1.0, dither=-0.1)
