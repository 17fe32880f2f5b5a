"""Independent platform futures drawn from one moment of a trajectory (platform_sim.futures)."""

from __future__ import annotations

import numpy as np
import pytest

from gss.episode.spec import EpisodeSpec, platform_trajectory
from platform_sim.futures import branch, consistent_move, continue_schedule
from platform_sim.impacts import ImpactConfig, ImpactSchedule
from platform_sim.motion import generate_motion, sample_axis
from platform_sim.presets import get_preset

AMP, VMAX, AMAX = np.radians(25), np.radians(30), np.radians(60)  # sim-tilt's roll


def _traj(impact: str = "none", motion: str = "double", seed: int = 3):
    return platform_trajectory(EpisodeSpec("sim-tilt", seed, 12.0, impact, motion=motion))


def _move(t: float, t0: float, T: float, x0: float, goal: float) -> np.ndarray:
    a = (np.array([t0]), np.array([T]), np.array([x0]), np.array([goal]))
    return np.array([c[0] for c in sample_axis(np.array([t]), a)])


@pytest.mark.parametrize("s", [0.05, 0.3, 0.5, 0.8, 0.97])
def test_a_move_consistent_with_the_state_passes_through_it_within_the_limits(s):
    x0, D, T = 0.1, -0.3, 1.5
    state = _move(s * T, 0.0, T, x0, x0 + D)
    got = consistent_move(*state, AMP, VMAX, AMAX, (0.4, 1.0), np.random.default_rng(0))
    assert got is not None
    elapsed, T2, start, goal = got
    assert np.allclose(_move(elapsed, 0.0, T2, start, goal), state, atol=1e-12)
    assert abs(start) <= AMP + 1e-9 and abs(goal) <= AMP + 1e-9
    assert 2 * abs(goal - start) / T2 <= VMAX + 1e-9
    assert 2 * np.pi * abs(goal - start) / T2**2 <= AMAX + 1e-9


def test_the_move_in_progress_is_drawn_not_read_from_the_episode():
    x0, D, T = 0.1, -0.3, 1.5
    state = _move(0.3 * T, 0.0, T, x0, x0 + D)
    goals = {
        round(consistent_move(*state, AMP, VMAX, AMAX, (0.4, 1.0), np.random.default_rng(i))[3], 6)
        for i in range(20)
    }
    assert len(goals) > 10  # the episode's own target (−0.2) is one of many


def test_a_state_no_move_of_the_preset_reaches_gives_none():
    too_fast = (0.0, 2 * VMAX, 0.0)
    assert consistent_move(*too_fast, AMP, VMAX, AMAX, (0.4, 1.0), np.random.default_rng(0)) is None


@pytest.mark.parametrize("impact", ["none", "platform", "push"])
def test_a_future_shares_the_past_and_is_smooth_at_the_branch(impact):
    traj = _traj(impact)
    for k in (0, 333, 1200, len(traj.t) - 2):
        fut = branch(traj, k, np.random.default_rng(k))
        for a, b in ((traj.pose, fut.pose), (traj.vel, fut.vel), (traj.impact, fut.impact)):
            assert np.array_equal(a[: k + 1], b[: k + 1])
        # one sample on: both continue from one state, so they part by at most two samples of
        # the largest acceleration (the impact pulses' ramps are far steeper than the motion's)
        acc = np.abs(np.concatenate([traj.acc, fut.acc])).max()
        assert np.abs(fut.vel[k + 1] - traj.vel[k + 1]).max() <= 2 * acc * traj.dt + 1e-12


def test_futures_differ_from_the_episode_and_from_each_other_and_repeat_by_seed():
    traj = _traj()
    k = 1000
    a, b = (branch(traj, k, np.random.default_rng(i)) for i in (1, 2))
    again = branch(traj, k, np.random.default_rng(1))
    assert np.array_equal(a.pose, again.pose)
    assert np.abs(a.pose[k + 400 :] - traj.pose[k + 400 :]).max() > np.radians(2)
    assert np.abs(a.pose[k + 400 :] - b.pose[k + 400 :]).max() > np.radians(2)


def test_a_future_does_not_depend_on_what_the_episode_did_after_the_branch():
    traj = _traj()
    k = 1000
    other = branch(traj, k, np.random.default_rng(7))  # same past, another future
    assert not np.array_equal(other.pose[k + 1 :], traj.pose[k + 1 :])
    a, b = (branch(t, k, np.random.default_rng(9)) for t in (traj, other))
    assert np.allclose(a.pose, b.pose, atol=1e-9) and np.allclose(a.vel, b.vel, atol=1e-9)


def test_futures_keep_the_preset_limits_and_exact_derivatives():
    p = get_preset("sim-tilt")
    traj = _traj(seed=5)
    for k in range(0, len(traj.t) - 1, 151):
        fut = branch(traj, k, np.random.default_rng(k))
        assert np.all(np.abs(fut.pose) <= p.amplitude + 1e-9)
        assert np.all(np.abs(fut.vel) <= p.max_vel + 1e-9)
        assert np.all(np.abs(fut.acc) <= p.max_acc + 1e-9)
        num = np.gradient(fut.pose[:, 3], fut.dt)
        assert np.abs(num - fut.vel[:, 3])[1:-1].max() < 0.2 * p.max_acc[3] * fut.dt * 10


def test_the_still_lead_in_of_a_single_leg_episode_stays_still():
    traj = _traj(motion="single")
    lead = round(traj.plan.offset / traj.dt)
    fut = branch(traj, 10, np.random.default_rng(0))
    assert np.array_equal(fut.pose[:lead], traj.pose[:lead])
    assert np.abs(fut.pose[lead + 400 :] - traj.pose[lead + 400 :]).max() > 0


def test_only_generated_trajectories_branch():
    traj = _traj()
    traj.plan = None
    with pytest.raises(ValueError, match="no motion plan"):
        branch(traj, 5, np.random.default_rng(0))
    with pytest.raises(IndexError):
        branch(_traj(), 10**6, np.random.default_rng(0))


def test_the_next_impact_is_drawn_from_what_is_left_of_its_gap():
    cfg = ImpactConfig(interval=(1.5, 3.0), first_after=1.0)
    sched = ImpactSchedule(
        np.array([1.2, 3.0, 5.5]), np.array([3, 4, 3]), np.array([1.0, -1, 1]), np.zeros(3)
    )
    nexts = []
    for i in range(200):
        s = continue_schedule(cfg, sched, 4.0, np.random.default_rng(i), 30.0)
        assert np.array_equal(s.times[:2], [1.2, 3.0])  # started ones play out
        nexts.append(s.times[2])
        gaps = np.diff(s.times[2:])
        assert np.all((gaps >= 1.5) & (gaps <= 3.0))
        assert s.times[-1] + cfg.active_duration <= 30.0
    nexts = np.array(nexts)
    # the last impact was at 3.0, so the next is uniform on [max(4.0, 4.5), 6.0]
    assert nexts.min() >= 4.5 and nexts.max() <= 6.0
    assert abs(nexts.mean() - 5.25) < 0.1
    # before the first one: uniform on [first_after, first_after + lo] after now
    first = [
        continue_schedule(cfg, sched, 0.5, np.random.default_rng(i), 30.0).times[0]
        for i in range(100)
    ]
    assert min(first) >= 1.0 and max(first) <= 2.5


def test_generated_motion_carries_the_plan_it_was_sampled_from():
    traj = generate_motion("sim-tilt", np.random.default_rng(4), 6.0, 0.005)
    for i, moves in traj.plan.moves.items():
        pose, vel, _ = sample_axis(traj.t, moves)
        assert np.array_equal(pose, traj.pose[:, i]) and np.array_equal(vel, traj.vel[:, i])
