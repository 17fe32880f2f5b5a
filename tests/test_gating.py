"""Contact-gated lift-off and touchdown (gss.control.gating), on a small synthetic motion."""

import numpy as np
import pytest

from gss.control.gating import ContactGate, GateConfig
from gss.estimation.system_variables import N_VARIABLES, index
from gss.motions import DOUBLE, LEFT

DT = 0.005
WEIGHT = 294.0
# 10 ticks double, 20 ticks on the left foot, then double again.
PHASE = np.r_[np.full(10, DOUBLE), np.full(20, LEFT), np.full(10, DOUBLE)]
N = len(PHASE)
LIFT, TOUCH = 9, 29  # the last double tick before the lift, the last single tick
SOLES = {"L": np.tile([0.0, 0.06, 0.0], (N, 1)), "R": np.tile([0.0, -0.06, 0.0], (N, 1))}
CENTRE = np.where((PHASE == DOUBLE)[:, None], 0.0, SOLES["L"])


def _gate(com_plan_y: float = 0.06, config: GateConfig | None = None) -> ContactGate:
    com_plan = np.tile([0.0, com_plan_y, 0.4], (N, 1))
    cfg = config or GateConfig()
    return ContactGate(PHASE, SOLES, CENTRE, com_plan, 0.09, 0.045, WEIGHT, DT, cfg)


def _x(com=(0.0, 0.06, 0.4), zmp=(0.0, 0.06), roll: float = 0.0) -> np.ndarray:
    x = np.zeros(N_VARIABLES)
    for i, a in enumerate("xyz"):
        x[index(f"com.{a}")] = com[i]
    x[index("zmp.x")], x[index("zmp.y")] = zmp
    x[index("platform.th1")] = roll
    return x


UNLOADED = np.array([WEIGHT, 0.0])  # all on the left sole
LOADED = np.array([WEIGHT - 100.0, 100.0])  # the right sole still carries 100 N (34 %)


def test_a_loaded_foot_never_lifts_and_a_late_unload_delays_lift_off():
    gate = _gate()
    for _ in range(50):
        assert gate.advance(LIFT, LOADED, _x()) == LIFT
    assert gate.state.liftoff_wait == 50
    assert gate.advance(LIFT, UNLOADED, _x()) == LIFT + 1  # unloaded: the plan goes on


def test_lift_off_waits_for_the_com_over_the_stance_sole():
    gate = _gate()
    assert gate.advance(LIFT, UNLOADED, _x(com=(0.0, 0.0, 0.4))) == LIFT  # between the feet
    assert gate.advance(LIFT, UNLOADED, _x(com=(0.0, 0.055, 0.4))) == LIFT + 1


def test_the_com_test_is_in_the_gravity_frame_on_a_tilted_platform():
    """Above the sole in platform axes is not above it on a 15° roll: the projection along
    gravity lands 0.4 · tan 15° ≈ 107 mm to the side."""
    gate = _gate()
    assert gate.advance(LIFT, UNLOADED, _x(roll=np.deg2rad(15))) == LIFT
    back = 0.06 - 0.4 * np.tan(np.deg2rad(15))  # the wrong way: 214 mm off the sole
    assert gate.advance(LIFT, UNLOADED, _x(com=(0.0, back, 0.4), roll=np.deg2rad(15))) == LIFT
    shifted = 0.06 + 0.4 * np.tan(np.deg2rad(15))  # where the CoM must be, in Σ_S axes
    up_hill = _x(com=(0.0, shifted, 0.4), roll=np.deg2rad(15))
    assert gate.advance(LIFT, UNLOADED, up_hill) == LIFT + 1


def test_a_gait_that_lifts_with_its_com_between_the_feet_is_gated_on_the_zmp():
    gate = _gate(com_plan_y=0.0)  # the plan's CoM is not over the sole at lift-off
    assert not gate.quasi_static[LIFT]
    between = (0.0, 0.0, 0.4)
    assert gate.advance(LIFT, UNLOADED, _x(com=between, zmp=(0.0, 0.0))) == LIFT
    assert gate.advance(LIFT, UNLOADED, _x(com=between, zmp=(0.0, 0.05))) == LIFT + 1


def test_touchdown_is_taken_from_the_force_sensor():
    gate = _gate(config=GateConfig(early_window_s=0.15, late_wait_s=0.2))
    landed = np.array([270.0, 24.0])  # 8 % on the landing foot
    assert gate.advance(TOUCH - 25, landed, _x()) == TOUCH - 24  # too early to be a landing
    assert gate.landing(TOUCH - 24) is None
    early = TOUCH - 10  # 50 ms before the planned touchdown: inside the early window
    assert gate.advance(early, landed, _x()) == early + 1  # the plan's clock runs on
    assert gate.state.early_touchdowns == 1
    assert gate.landing(early + 1) == TOUCH + 1  # standing on the foot that has landed
    assert gate.advance(TOUCH + 1, landed, _x()) == TOUCH + 2  # the plan caught up
    assert gate.landing(TOUCH + 2) is None
    gate.reset()
    late = round(0.2 / DT)
    for _ in range(late):
        assert gate.advance(TOUCH, UNLOADED, _x()) == TOUCH  # not down yet: the plan waits
    assert gate.advance(TOUCH, UNLOADED, _x()) == TOUCH + 1  # then it goes on
    assert gate.state.touchdown_wait == late
    assert _gate().advance(TOUCH, UNLOADED, _x()) == TOUCH + 1  # by default it does not wait


def test_without_measurements_the_plan_runs_on_its_timer():
    gate = _gate()
    assert [gate.advance(k, None, None) for k in range(N)] == list(range(1, N + 1))


@pytest.mark.parametrize("motion", ["single", "stepping"])
def test_in_an_episode_no_foot_lifts_while_it_carries_more_than_the_threshold(motion):
    from gss.episode.run import run_episode
    from gss.episode.spec import EpisodeSpec

    spec = EpisodeSpec(preset="static", seed=2, duration=5.0, controller="TC1", motion=motion)
    res = run_episode(spec)
    stance, ft = res.signals["stance"], res.signals["ft"]
    lifts = np.flatnonzero((stance[1:] >= 2) & (stance[:-1] < 2)) + 1
    assert lifts.size >= 1
    for k in lifts:
        swing = 1 if stance[k] == 2 else 0  # stance code 2: on the left, the right swings
        assert ft[k - 1, swing, 2] < GateConfig().unload * WEIGHT


SWING_LOADED = np.array([WEIGHT - 40.0, 40.0])  # the right (swing) sole has met the platform


def _walk(gate, start: int, stop: int, loads) -> int:
    """Run the clock from `start` until it passes `stop`, with the same loads every tick."""
    t = start
    while t <= stop:
        t = gate.advance(t, loads, _x())
    return t


def test_a_late_touchdown_is_timed_until_the_foot_takes_load():
    gate = _gate()
    t = _walk(gate, 0, TOUCH, UNLOADED)  # the right foot in the air through the plan's touchdown
    assert t == TOUCH + 1 and gate.state.touchdowns == 0
    t = _walk(gate, t, TOUCH + 3, UNLOADED)  # three double-support ticks still unloaded
    gate.advance(t, SWING_LOADED, _x())
    assert gate.state.touchdowns == 1
    assert gate.state.touchdown_delay_s(DT) == pytest.approx(3 * DT)
    _walk(gate, t, N - 3, SWING_LOADED)  # later loads change nothing
    assert gate.state.touchdowns == 1


def test_an_early_touchdown_counts_the_ticks_it_was_ahead():
    gate = _gate()
    t = _walk(gate, 0, TOUCH - 5, UNLOADED)
    _walk(gate, t, N - 3, SWING_LOADED)  # the foot takes load 5 ticks before the plan's touchdown
    assert gate.state.touchdowns == 1
    assert gate.state.touchdown_delay_s(DT) == pytest.approx(-5 * DT)


def test_a_foot_that_never_takes_load_is_late_until_the_next_lift_off():
    phase = np.r_[np.full(10, DOUBLE), np.full(20, LEFT), np.full(10, DOUBLE), np.full(10, LEFT)]
    n = len(phase)
    soles = {leg: np.tile(pos[0], (n, 1)) for leg, pos in SOLES.items()}
    centre = np.where((phase == DOUBLE)[:, None], 0.0, soles["L"])
    com_plan = np.tile([0.0, 0.06, 0.4], (n, 1))
    gate = ContactGate(phase, soles, centre, com_plan, 0.09, 0.045, WEIGHT, DT)
    assert gate.state.touchdown_delay_s(DT) is None  # no touchdown yet
    t = 0
    while t < 41:
        t = gate.advance(t, UNLOADED, _x())
    assert gate.state.touchdowns == 1
    assert gate.state.touchdown_delay_s(DT) == pytest.approx(10 * DT)  # ticks 30-39, then lift-off


def test_a_brush_of_the_platform_in_mid_swing_is_no_touchdown():
    gate = _gate()
    t = _walk(gate, 0, TOUCH - 12, UNLOADED)
    t = _walk(gate, t, TOUCH - 10, SWING_LOADED)  # three ticks on the platform, then off again
    t = _walk(gate, t, TOUCH - 2, UNLOADED)
    _walk(gate, t, N - 3, SWING_LOADED)  # down for good 2 ticks before the plan's touchdown
    assert gate.state.touchdowns == 1
    assert gate.state.touchdown_delay_s(DT) == pytest.approx(-2 * DT)
