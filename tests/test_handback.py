"""The blended hand-back of the swing foot (gss.control.handback) on hand-made cases."""

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from gss.control.handback import MAX_BLEND_S, SwingHandback, quintic_decay
from gss.control.targets import MotionTargets
from gss.motions import make_motion

DT = 0.005


def test_quintic_starts_at_the_error_and_rate_and_ends_at_rest():
    d0, v0, T = np.array([0.05, -0.02]), np.array([0.3, 0.1]), np.array([0.4, 0.4])
    d, v, a = quintic_decay(d0, v0, np.zeros(2), T)
    assert d == pytest.approx(d0) and v == pytest.approx(v0) and a == pytest.approx(0.0)
    for t in (0.4, 0.55):
        d, v, a = quintic_decay(d0, v0, np.full(2, t), T)
        assert np.abs(np.concatenate([d, v, a])).max() < 1e-12
    # hand-computed at s = 1/2: h0 = 1/2, h1 = 1/2 − 6/8 + 8/16 − 3/32 = 5/32
    d, _, _ = quintic_decay(d0, v0, np.full(2, 0.2), T)
    assert d == pytest.approx(d0 * 0.5 + v0 * 0.4 * 5 / 32)


def test_quintic_rate_and_acceleration_are_the_derivatives():
    d0, v0, T = np.array([0.05]), np.array([-0.4]), np.array([0.3])
    t = np.linspace(0.01, 0.29, 15)
    h = 1e-6
    dp, _, _ = quintic_decay(d0, v0, t + h, T)
    dm, _, _ = quintic_decay(d0, v0, t - h, T)
    _, vp, _ = quintic_decay(d0, v0, t + h, T)
    _, vm, _ = quintic_decay(d0, v0, t - h, T)
    _, v, a = quintic_decay(d0, v0, t, T)
    assert v == pytest.approx((dp - dm) / (2 * h), abs=1e-6)
    assert a == pytest.approx((vp - vm) / (2 * h), abs=1e-4)


def _stepping():
    return MotionTargets(make_motion("stepping", np.random.default_rng(3), 8.0))


def _foot_off_plan(target, dp, dr, dv):
    """A task state whose swing foot is off the target by dp, rotation vector dr, rate dv."""
    return SimpleNamespace(
        swing_pos=target.swing_pos + dp,
        swing_rot=pin.exp3(dr) @ target.swing_rot,
        swing_vel=target.swing_vel + dv,
    )


def test_a_free_foot_is_handed_back_from_where_it_is_to_the_plan_by_touchdown():
    steps = _stepping()
    fs = steps.motion.footsteps[0]
    hb = SwingHandback(DT)
    free = np.zeros(6, dtype=bool)
    tracked = np.ones(6, dtype=bool)
    dp, dr, dv = np.array([0.04, -0.02, 0.01]), np.array([0.0, 0.0, 0.1]), np.full(6, 0.05)
    for k in range(fs.tick_lift, fs.tick_land - 100):  # free: the target is the plan itself
        t = steps.target(k)
        assert hb.target(t, _foot_off_plan(t, dp, dr, dv), free) is t
    back = fs.tick_land - 100  # 0.5 s before touchdown, tracked again
    t = steps.target(back)
    out = hb.target(t, _foot_off_plan(t, dp, dr, dv), tracked)
    assert out.swing_pos == pytest.approx(t.swing_pos + dp)  # no step in the PD error
    assert pin.log3(out.swing_rot @ t.swing_rot.T) == pytest.approx(dr)
    assert out.swing_vel == pytest.approx(t.swing_vel + dv)
    errs = []
    for k in range(back + 1, fs.tick_land):
        t = steps.target(k)
        out = hb.target(t, _foot_off_plan(t, 0, np.zeros(3), 0), tracked)
        errs.append(np.linalg.norm(out.swing_pos - t.swing_pos))
    assert errs[0] > 0.03 and errs[-1] < 1e-5  # on the plan by touchdown (third-order contact)
    land = steps.target(fs.tick_land)
    assert hb.target(land, _foot_off_plan(land, dp, dr, dv), tracked) is land  # double support


def test_only_rows_that_were_free_are_blended_and_a_blend_without_touchdown_is_bounded():
    one = MotionTargets(make_motion("single", np.random.default_rng(3), 6.0))
    k0 = int(np.flatnonzero([len(one.target(k).stance) == 1 for k in range(one.n)])[5])
    hb = SwingHandback(DT)
    fb_free = np.array([True, True, False, False, False, False])  # FB leaves swing x, y free
    dp = np.array([0.03, 0.02, 0.01])
    t = one.target(k0)
    hb.target(t, _foot_off_plan(t, dp, np.zeros(3), 0), ~fb_free)
    t = one.target(k0 + 1)
    out = hb.target(t, _foot_off_plan(t, dp, np.zeros(3), 0), np.ones(6, dtype=bool))
    assert out.swing_pos == pytest.approx(t.swing_pos + [0.03, 0.02, 0.0])  # z was tracked
    n = round(MAX_BLEND_S / DT)
    for k in range(k0 + 2, k0 + 2 + n):
        t = one.target(k)
        out = hb.target(t, _foot_off_plan(t, 0, np.zeros(3), 0), np.ones(6, dtype=bool))
    assert out is t  # no touchdown ahead: done within MAX_BLEND_S
