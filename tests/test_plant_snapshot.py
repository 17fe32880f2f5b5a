"""Plant snapshots: a restored plant is the saved one, down to the sensor model's generator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from platform_sim.impacts import ImpactConfig
from platform_sim.motion import generate_motion
from robot_io.pybullet_plant import PlantConfig, PybulletPlant

START, SAVE, AHEAD = 0, 60, 80  # ticks: reset, snapshot, and how far past it


@pytest.fixture(scope="module")
def plant():
    with PybulletPlant(PlantConfig(sensor_noise=True)) as p:
        yield p


@pytest.fixture(scope="module")
def traj():
    rng = np.random.default_rng(5)
    return generate_motion("table9-row4", rng, 1.0, 0.005, ImpactConfig(kind="platform"))


def deep_state(obj: object) -> object:
    """Everything `obj` holds, by value and recursively, in a form `==` compares exactly (NaN
    included); objects from outside robot_io (pybullet, pinocchio, partials) by type only."""
    if isinstance(obj, np.ndarray):
        return ("array", obj.dtype.str, obj.shape, obj.tobytes())
    if isinstance(obj, np.random.Generator):
        return ("rng", repr(obj.bit_generator.state))
    if isinstance(obj, float | np.floating):
        return ("float", float(obj).hex())
    if obj is None or isinstance(obj, bool | int | str | np.integer | np.bool_):
        return obj
    if isinstance(obj, tuple | list):
        return (type(obj).__name__, tuple(deep_state(v) for v in obj))
    if isinstance(obj, dict | frozenset | set):
        items = obj.items() if isinstance(obj, dict) else ((v, None) for v in obj)
        return ("map", tuple(sorted((repr(k), deep_state(v)) for k, v in items)))
    if type(obj).__module__.startswith("robot_io") and hasattr(obj, "__dict__"):
        # (the plant's reset count differs between two runs by design)
        own = {k: v for k, v in vars(obj).items() if k != "_epoch"}
        return (type(obj).__name__, deep_state(own))
    if dataclasses.is_dataclass(obj):
        return (type(obj).__name__, deep_state(vars(obj)))
    return ("opaque", type(obj).__qualname__)


def _run(hold_posture, plant: PybulletPlant, traj, k0: int, k1: int) -> np.ndarray:
    """Readings of ticks k0+1 … k1 while holding the posture on the moving platform."""
    out = []
    for k in range(k0, k1):
        r = hold_posture(plant, traj, k)
        out.append(np.concatenate([r.joint_pos, r.gyro, r.accel, r.ft.ravel(), [r.sim_time]]))
    return np.array(out)


def test_snapshot_restore_step_repeats_the_run_without_it_bit_for_bit(plant, traj, hold_posture):
    plant.reset(7, traj.pose[0])
    straight = _run(hold_posture, plant, traj, START, SAVE + AHEAD)
    end_state = deep_state(plant)

    plant.reset(7, traj.pose[0])
    _run(hold_posture, plant, traj, START, SAVE)
    snap = plant.save()
    at_save = deep_state(plant)
    ahead = _run(hold_posture, plant, traj, SAVE, SAVE + AHEAD)
    assert ahead.tobytes() == straight[SAVE:].tobytes()
    for _ in range(2):
        plant.restore(snap)
        assert deep_state(plant) == at_save  # every attribute, the sensor model's included
        again = _run(hold_posture, plant, traj, SAVE, SAVE + AHEAD)
        assert again.tobytes() == straight[SAVE:].tobytes()
        assert deep_state(plant) == end_state
    plant.discard(snap)


def test_new_run_state_is_saved_without_being_listed(plant, traj, hold_posture):
    """State someone adds later to the sensor model, the failure monitor or the plant itself
    is restored too: a snapshot copies the objects, not a list of names."""
    plant.reset(3, traj.pose[0])
    _run(hold_posture, plant, traj, START, 5)
    plant.sensor_model.new_filter_state = np.array([1.0, 2.0])
    plant.failure_monitor.new_counter = 4
    plant.new_plant_state = [0.5]
    snap = plant.save()
    at_save = deep_state(plant)
    plant.sensor_model.new_filter_state[:] = -1.0
    plant.failure_monitor.new_counter += 1
    plant.new_plant_state.append(1.0)
    _run(hold_posture, plant, traj, 5, 10)
    assert deep_state(plant) != at_save
    plant.restore(snap)
    assert deep_state(plant) == at_save
    assert plant.sensor_model.new_filter_state.tolist() == [1.0, 2.0]
    assert plant.failure_monitor.new_counter == 4 and plant.new_plant_state == [0.5]
    plant.discard(snap)
    for obj, name in (
        (plant.sensor_model, "new_filter_state"),
        (plant.failure_monitor, "new_counter"),
        (plant, "new_plant_state"),
    ):
        delattr(obj, name)


def test_the_world_is_not_copied_and_a_restored_failure_is_the_saved_one(plant, traj):
    plant.reset(1, traj.pose[0])
    snap = plant.save()
    assert {"_client", "kin", "params", "robot_id"}.isdisjoint(snap.attrs)
    assert {"sensor_model", "failure_monitor", "tick", "truth"} <= set(snap.attrs)
    plant.failure_monitor.judge(np.array([1.0, 0.0]), True, plant.sim_time)  # over 45°
    assert plant.failed and not math.isnan(plant.failure_monitor.time)
    plant.restore(snap)
    assert not plant.failed and math.isnan(plant.failure_monitor.time)
    plant.discard(snap)


def test_an_episode_does_not_depend_on_the_ones_run_on_the_plant_before(plant):
    """pybullet keeps contact and solver history that no saved state covers: the reset
    rebuilds the world, so a single-leg episode repeats bit for bit on a used plant."""
    from gss.episode.run import run_episode
    from gss.episode.spec import EpisodeSpec

    spec = EpisodeSpec("sim-tilt", 1003, 0.3, controller="TE1", motion="single")
    first = run_episode(spec, plant=plant)
    run_episode(EpisodeSpec("sim-tilt", 4, 0.5, "platform", controller="TC1"), plant=plant)
    again = run_episode(spec, plant=plant)
    assert np.array_equal(first.signals["joint_pos"], again.signals["joint_pos"])


def test_a_snapshot_of_an_earlier_episode_is_refused(plant):
    plant.reset(0)
    old = plant.save()
    plant.reset(0)
    with pytest.raises(ValueError, match="earlier episode"):
        plant.restore(old)
    plant.discard(old)  # harmless: the reset freed it
    assert old.state_id is None
