"""Reference motions: swing trajectories, the LIPM pattern generator and the three motions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gss.motions import (
    DOUBLE,
    STANCE,
    DoubleStance,
    SingleStance,
    Stepping,
    SwingTrajectory,
    make_motion,
    preview_control,
    preview_gains,
)
from gss.motions.leg_ik import configurations
from robot_io.contact import SupportZone

DT = 0.005


@pytest.fixture(scope="module")
def motions():
    """Short episodes of each motion (module scope: built once, ≈ 0.3 s together)."""
    return {
        "double": DoubleStance(1.0),
        "single": SingleStance("R", duration=3.5),
        "stepping": Stepping(np.random.default_rng(7), 9.0),
    }


def _rot(euler: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("ZYX", euler[..., ::-1]).as_matrix()


def _trapezoid_error(x: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """Per-interval mismatch of x(k+1) − x(k) against the trapezoid integral of v, (N−1, ...)."""
    return np.abs(x[1:] - x[:-1] - dt / 2 * (v[1:] + v[:-1]))


# ------------------------------------------------------------------------------ swing


def test_swing_rests_at_both_ends_and_lands_exactly():
    start = np.array([0.0, -0.0625, 0.0, 0.0, 0.0, 0.0])
    end = np.array([0.05, -0.08, 0.0, 0.0, 0.0, 0.07])
    sw = SwingTrajectory(start, end, t_lift=1.0, duration=0.8, height=0.04)
    t = np.arange(0.0, 2.5, DT)
    pose, vel, acc = sw.evaluate(t)
    lift, land = round(1.0 / DT), round(1.8 / DT)
    np.testing.assert_array_equal(pose[: lift + 1], np.tile(start, (lift + 1, 1)))
    np.testing.assert_allclose(pose[land:], np.tile(end, (len(t) - land, 1)), atol=1e-15)
    for k in (lift, land):
        assert np.all(vel[k] == 0) and np.all(acc[k] == 0)
    ends = sw.evaluate(np.array([1.0, 1.8]))
    np.testing.assert_allclose(ends[1], 0, atol=1e-12)  # at rest at lift-off and touchdown
    np.testing.assert_allclose(ends[2], 0, atol=1e-12)
    assert pose[:, 2].max() == pytest.approx(0.04, abs=1e-12)  # the step height, at mid-swing
    assert _trapezoid_error(pose, vel, DT).max() < 1e-6  # dt³/12 · jerk (≈ 30 m/s³)
    assert _trapezoid_error(vel, acc, DT).max() < 1e-5


# ------------------------------------------------------------------------------ LIPM


def test_preview_control_tracks_the_zmp_reference():
    """ZMP of the cart-table CoM (c − z_c/g c̈) follows a stepping-like reference."""
    gains = preview_gains(0.42, DT)
    t = np.arange(0.0, 10.0, DT)
    knots_t = [0, 2.0, 2.4, 3.2, 3.6, 4.4, 4.8, 5.6, 6.0, 6.8, 7.2]
    knots_y = [0, 0, 0.07, 0.07, -0.07, -0.07, 0.07, 0.07, -0.07, -0.07, 0]
    knots_x = [0, 0, 0, 0, 0.04, 0.04, 0.08, 0.08, 0.05, 0.05, 0.05]
    ref = np.column_stack([np.interp(t, knots_t, knots_x), np.interp(t, knots_t, knots_y)])
    com = preview_control(ref, gains)
    zmp = com.pos - 0.42 / 9.81 * com.acc
    np.testing.assert_allclose(zmp, com.zmp, atol=1e-15)
    err = np.linalg.norm(zmp - ref, axis=1)
    assert err.max() < 0.006 and np.sqrt(np.mean(err**2)) < 0.002
    assert err[t > 9.0].max() < 1e-5  # settled over the last reference point
    np.testing.assert_allclose(com.acc[0], 0, atol=1e-3)  # starts from rest, no jerk kick
    # Consistent derivatives: the discrete model integrates exactly (jerk piecewise constant).
    assert _trapezoid_error(com.pos, com.vel, DT).max() < 1e-7  # dt³/12 · jerk
    assert _trapezoid_error(com.vel, com.acc, DT).max() < 1e-12


# ------------------------------------------------------------------------------ motions


@pytest.mark.parametrize("name", ["double", "single", "stepping"])
def test_joint_angles_reproduce_the_sampled_poses(motions, kin, name):
    """FK (pinocchio) of θ^d at the sampled torso pose: both soles, the CoM, and X_F."""
    a = motions[name].arrays
    rot_t = _rot(a.torso_pose[:, 3:])
    q = configurations(kin, a.torso_pose[:, :3], rot_t, a.joints)
    for k in range(0, len(a), 3):
        soles = kin.sole_poses(q[k])
        for s in "LR":
            np.testing.assert_allclose(soles[s].translation, a.sole_pose[s][k, :3], atol=1e-6)
            np.testing.assert_allclose(soles[s].rotation, _rot(a.sole_pose[s][k, 3:]), atol=1e-6)
        np.testing.assert_allclose(kin.com(q[k]), a.com[k], atol=1e-6)
        swing = soles["R" if a.reference[k] == 0 else "L"]
        rel_pos = rot_t[k].T @ (swing.translation - a.torso_pose[k, :3])
        np.testing.assert_allclose(rel_pos, a.foot_pose[k, :3], atol=1e-6)
        np.testing.assert_allclose(rot_t[k].T @ swing.rotation, _rot(a.foot_pose[k, 3:]), atol=1e-6)


@pytest.mark.parametrize("name", ["double", "single", "stepping"])
def test_rates_are_the_derivatives_of_the_poses(motions, name):
    """Every pose's rate and acceleration integrate (trapezoid rule) to its change per tick."""
    a = motions[name].arrays
    # X_F changes feet when the reference leg changes; skip those intervals.
    same_foot = np.diff(a.reference) == 0
    groups = {
        "torso": (a.torso_pose, a.torso_vel, a.torso_acc, None),
        "foot": (a.foot_pose, a.foot_vel, a.foot_acc, same_foot),
        "com": (a.com, a.com_vel, a.com_acc, None),
        "joints": (a.joints, a.joint_vel, a.joint_acc, None),
        **{f"sole {s}": (a.sole_pose[s], a.sole_vel[s], a.sole_acc[s], None) for s in "LR"},
    }
    for label, (x, v, acc, mask) in groups.items():
        e_v, e_a = _trapezoid_error(x, v, a.dt), _trapezoid_error(v, acc, a.dt)
        if mask is not None:
            e_v, e_a = e_v[mask], e_a[mask]
        # Per-tick changes are up to ~1e-2 (rad or m); the mismatch is O(dt³ · jerk).
        assert e_v.max() < 2e-5, label
        assert e_a.max() < 5e-4, label


@pytest.mark.parametrize("name", ["double", "single", "stepping"])
def test_joint_references_stay_inside_the_robot_limits(motions, kin, name):
    a, p = motions[name].arrays, kin.params
    assert np.all(a.joints >= p.lower) and np.all(a.joints <= p.upper)
    assert np.all(np.abs(a.joint_vel) <= p.max_velocity)
    assert np.all(np.abs(a.joint_acc) <= p.max_acceleration)


def _corners(kin, pose: np.ndarray) -> np.ndarray:
    """Sole corners (4, 2) on the platform plane for a sole pose (6)."""
    local = kin.params.sole_corners_local()
    return (pose[:3] + local @ _rot(pose[3:]).T)[:, :2]


@pytest.mark.parametrize("name", ["double", "single", "stepping"])
def test_com_over_the_support(motions, kin, name):
    """CoM target inside the support zone in double stance, over the stance sole in single."""
    a = motions[name].arrays
    for k in range(0, len(a), 2):
        stance = STANCE[int(a.phase[k])]
        zone = SupportZone(np.concatenate([_corners(kin, a.sole_pose[s][k]) for s in stance]))
        assert zone.margin(a.com[k, :2]) > 0.005, (name, k, stance)
        for s in stance:  # stance soles flat on the platform and still
            assert abs(a.sole_pose[s][k, 2]) < 1e-12 and np.all(a.sole_vel[s][k] == 0)


def test_double_stance_is_the_nominal_posture(motions):
    a = motions["double"].arrays
    assert np.all(a.phase == DOUBLE)
    mid = 0.5 * (a.sole_pose["L"][:, :2] + a.sole_pose["R"][:, :2])
    np.testing.assert_allclose(mid, 0, atol=1e-12)
    np.testing.assert_allclose(a.com[:, :2], 0, atol=1e-9)
    np.testing.assert_allclose(a.torso_pose[:, 3:], 0, atol=1e-15)
    for field in ("torso_vel", "com_vel", "joint_vel", "foot_vel", "joint_acc"):
        assert np.all(getattr(a, field) == 0), field


def test_single_stance_shifts_then_lifts(motions):
    m = motions["single"]
    a = m.arrays
    first = m.sample(0)
    assert first.stance == ("L", "R") and first.reference_leg == "R" and first.swing_leg == "L"
    last = m.sample(m.n_ticks - 1)
    assert last.stance == ("R",)
    np.testing.assert_allclose(last.com[:2], last.sole_pose["R"][:2], atol=1e-9)
    assert last.sole_pose["L"][2] == pytest.approx(0.04, abs=1e-12)
    lifted = a.sole_pose["L"][:, 2] > 0
    np.testing.assert_array_equal(lifted, a.phase != DOUBLE)
    np.testing.assert_allclose(a.torso_pose[:, 3:], 0, atol=1e-15)  # torso upright


def test_stepping_lands_on_its_plan(motions, kin):
    m = motions["stepping"]
    a = m.arrays
    assert len(m.footsteps) >= 3
    for st in m.footsteps:
        np.testing.assert_allclose(a.sole_pose[st.side][st.tick_land], st.landing, atol=1e-12)
        np.testing.assert_allclose(a.sole_vel[st.side][st.tick_land], 0, atol=1e-12)
        swing = slice(st.tick_lift + 1, st.tick_land)
        assert np.all(a.sole_pose[st.side][swing, 2] > 0)
        assert np.all(a.phase[swing] == (2 if st.side == "L" else 1))
        assert m.sample(st.tick_land).reference_leg == st.side  # switches at touchdown
    # Feet stay apart: the left sole's corners all left of the right sole's.
    for k in range(0, len(a), 5):
        left, right = (_corners(kin, a.sole_pose[s][k]) for s in "LR")
        assert left[:, 1].min() - right[:, 1].max() > 0.01
    # After the last step: double stance, at rest, CoM between the feet.
    tail = slice(m.footsteps[-1].tick_land, None)
    assert np.all(a.phase[tail] == DOUBLE)
    assert np.abs(a.com_vel[-1]).max() < 1e-3


def test_stepping_plan_is_seeded():
    def plan(seed: int) -> np.ndarray:
        m = Stepping(np.random.default_rng(seed), 5.0)
        return np.array([np.concatenate([[st.tick_lift], st.landing]) for st in m.footsteps])

    np.testing.assert_array_equal(plan(11), plan(11))
    a, b = plan(11), plan(12)
    assert a.shape != b.shape or not np.allclose(a, b)


def test_samples_past_the_end_hold_and_bad_names_fail(motions):
    m = motions["single"]
    s = m.sample(m.n_ticks + 100)
    assert s.tick == m.n_ticks + 100
    np.testing.assert_array_equal(s.joints, m.sample(m.n_ticks - 1).joints)
    assert np.all(s.joint_vel == 0) and np.all(s.sole_vel["L"] == 0)  # held at rest
    k = m.n_ticks // 2
    mid = m.at(k)
    assert mid.time == pytest.approx(k * DT)
    np.testing.assert_array_equal(mid.foot_pose, m.arrays.foot_pose[k])
    np.testing.assert_array_equal(mid.sole_acc["L"], m.arrays.sole_acc["L"][k])
    with pytest.raises(IndexError):
        m.sample(-1)
    with pytest.raises(ValueError, match="unknown motion"):
        make_motion("walk", np.random.default_rng(0), 1.0)
    assert isinstance(make_motion("double", np.random.default_rng(0), 0.5), DoubleStance)
