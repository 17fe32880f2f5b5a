"""The known answer as a controller: the Table 5 controller of the platform regime that moves."""

from __future__ import annotations

import numpy as np
import pytest

from gss.catalog import applies, check_controller
from gss.control.regime_switch import DEFAULT_ANSWER, RegimeController, parse_regime
from gss.control.targets import motion_targets
from gss.episode.factory import check_controller_ready, make_controller
from platform_sim import generate_motion, get_preset


def test_regime_names_parse_to_a_controller_per_regime():
    assert parse_regime("regime") == DEFAULT_ANSWER == (("jolt-z", "TC1"), ("shake-xy", "TE1"))
    assert parse_regime("regime?shake-xy=TE2&jolt-z=TB1") == (
        ("shake-xy", "TE2"),
        ("jolt-z", "TB1"),
    )
    check_controller("regime?jolt-z=TC1&shake-xy=TE1")
    assert applies("regime", "single")
    for bad, needle in [
        ("regime?jolt=TC1&shake-xy=TE1", "unknown platform preset 'jolt'"),
        ("regime?known-answer=TC1&shake-xy=TE1", "plain preset that moves"),
        ("regime?static=TC1&shake-xy=TE1", "plain preset that moves"),
        ("regime?jolt-z=gss&shake-xy=TE1", "Table 5 controller"),
        ("regime?jolt-z=TC1", "two or more regimes"),
        ("regime?sim-tilt=TC1&table9-row1=TE1", "moving different axes"),
    ]:
        with pytest.raises(ValueError, match=needle):
            check_controller_ready(bad)


def test_the_regime_is_the_one_whose_axes_move():
    ctrl = RegimeController(motion=motion_targets("single", duration=1.0))
    vel = np.zeros(6)
    assert ctrl.regime(vel) is None
    vel[2] = -0.1
    assert ctrl.regime(vel) == 0
    vel[:] = 0.0
    vel[1] = 1e-9
    assert ctrl.regime(vel) == 1
    vel[:] = 0.0
    vel[3] = 0.2  # a tilt is neither regime
    assert ctrl.regime(vel) is None


def test_on_the_known_answer_platform_it_runs_each_regimes_controller():
    duration = 12.0
    traj = generate_motion(get_preset("known-answer"), np.random.default_rng(5), duration)
    ctrl = make_controller("regime", motion=motion_targets("single", duration=duration))
    assert isinstance(ctrl, RegimeController)
    ctrl.reset(np.random.default_rng(0))
    assert ctrl.current_controller == "TC1" and ctrl.name == "regime"
    regimes = traj.plan.regime_at(traj.t)
    answer = {0: "TC1", 1: "TE1"}
    seen = set()
    for k in range(0, len(traj), 5):
        moving = bool(np.any(traj.vel[k] != 0))
        ctrl.command(traj.pose[k], traj.vel[k], traj.acc[k])
        if moving:  # at rest the last regime's controller holds
            assert ctrl.current_controller == answer[int(regimes[k])], traj.t[k]
            seen.add(ctrl.current_controller)
    assert seen == {"TC1", "TE1"} and ctrl.name == "regime"
