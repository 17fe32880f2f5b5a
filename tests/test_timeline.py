"""Single-leg stance is a stance: the platform holds still until the robot is on one leg."""

import numpy as np
import pytest

from gss.control.targets import MotionTargets
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec, episode_motion, episode_ticks, platform_trajectory
from gss.timeline import (
    SINGLE_HOLD_S,
    SINGLE_LIFT_S,
    SINGLE_SHIFT_S,
    CommandPipe,
    check_command_delay,
    platform_start,
)
from platform_sim.motion import delayed, generate_motion
from robot_io.pybullet_plant import PybulletPlant

DT = 0.005


def test_only_single_stance_has_a_lead_in():
    assert platform_start("double") == platform_start("stepping") == 0.0
    on_one_leg = SINGLE_HOLD_S + SINGLE_SHIFT_S + SINGLE_LIFT_S
    assert platform_start("single") > on_one_leg


def test_delayed_trajectory_is_still_then_the_same_motion():
    traj = generate_motion("sim-tilt", np.random.default_rng(3), 2.0, DT, None)
    late = delayed(traj, 100)
    assert len(late) == len(traj) + 100
    assert np.allclose(late.t, np.arange(len(late)) * DT)
    assert np.all(late.pose[:100] == traj.pose[0])
    assert not late.vel[:100].any() and not late.acc[:100].any()
    assert np.array_equal(late.pose[100:], traj.pose)
    assert np.array_equal(late.vel[100:], traj.vel)
    assert delayed(traj, 0) is traj


def test_single_stance_episode_has_the_full_platform_motion_after_its_lead_in():
    spec = {"preset": "sim-tilt", "seed": 11, "duration": 4.0, "impact": "platform"}
    double = platform_trajectory(EpisodeSpec(**spec, motion="double"), DT)
    single = platform_trajectory(EpisodeSpec(**spec, motion="single"), DT)
    lead = round(platform_start("single") / DT)
    assert len(single) == len(double) + lead
    assert np.array_equal(single.pose[lead:], double.pose)
    assert np.array_equal(single.impact[lead:], double.impact)
    assert np.allclose(single.impact_times, double.impact_times + lead * DT)
    assert np.all(single.pose[:lead] == 0.0)  # the platform starts level and at rest
    assert episode_ticks(4.0, DT, "single") == len(single) - 1
    assert episode_ticks(4.0, DT, "double") == len(double) - 1


def test_a_command_acts_delay_ticks_after_it_was_computed():
    now = CommandPipe(0, "hold")
    assert [now.push(k) for k in range(3)] == [0, 1, 2] and now.pending == []
    late = CommandPipe(1, "hold")
    assert [late.push(k) for k in range(3)] == ["hold", 0, 1] and late.pending == [2]
    for bad in (2, -1, 1.0, True, "1"):
        with pytest.raises(ValueError, match="command_delay"):
            check_command_delay(bad)


class _StepLog(PybulletPlant):
    """A plant that remembers the joint targets of every step."""

    def step(self, joint_pos, *args, **kwargs):
        self.applied.append(np.array(joint_pos))
        return super().step(joint_pos, *args, **kwargs)


@pytest.mark.parametrize("delay", [0, 1])
def test_the_runner_steps_with_the_command_of_tick_k_minus_delay(delay):
    plant = _StepLog()
    plant.applied = []
    try:
        spec = EpisodeSpec(seed=2, duration=0.1, controller="TC1", command_delay=delay)
        res = run_episode(spec, plant=plant)
    finally:
        plant.close()
    computed = res.signals["command_pos"]
    applied = np.array(plant.applied)  # the step k -> k+1 for k = 0 .. 19
    assert len(applied) == res.ticks == 20
    assert np.array_equal(applied[delay:], computed[: len(applied) - delay])
    if delay:  # until the first command acts, the posture the plant was reset in
        first = MotionTargets(episode_motion("double", 2, 0.1)).target(0).theta
        assert np.array_equal(applied[0], first)
