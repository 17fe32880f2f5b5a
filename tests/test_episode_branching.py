"""An episode stepped through a cursor, saved and continued differently (gss.episode.branching)."""

from __future__ import annotations

import numpy as np
import pytest

from gss.episode.branching import EpisodeCursor
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from platform_sim.futures import branch
from robot_io.pybullet_plant import PlantConfig, PybulletPlant


@pytest.fixture(scope="module")
def plant():
    p = PybulletPlant(PlantConfig(sensor_noise=True))
    yield p
    p.close()


def _branch_off(
    c: EpisodeCursor, other: EpisodeCursor, names: tuple[str, ...], ticks: int | None
) -> None:
    """Run `other` from c's state as each of `names` on a fresh future, then restore c's."""
    saved = c.save()
    for name in names:
        other.load(saved, name, branch(c.traj, c.k, np.random.default_rng(c.k)))
        for _ in range(other.n if ticks is None else ticks):
            if other.done:
                break
            other.advance()
    c.plant.restore(saved.plant)
    c.discard(saved)


def _joints(cursor: EpisodeCursor, interrupt=None) -> np.ndarray:
    out = [cursor.reading.joint_pos.copy()]
    while not cursor.done:
        if interrupt is not None:
            interrupt(cursor)
        cursor.advance()
        out.append(cursor.reading.joint_pos.copy())
    return np.array(out)


@pytest.mark.parametrize(
    "motion,controller,impact,duration",
    [("double", "TC1", "platform", 1.5), ("single", "TE1", "none", 0.5)],
)
def test_a_cursor_is_the_episode_and_branching_from_it_leaves_it_alone(
    plant, motion, controller, impact, duration
):
    spec = EpisodeSpec("sim-tilt", 1003, duration, impact, controller=controller, motion=motion)
    ref = run_episode(spec, plant=plant)
    trunk, other = EpisodeCursor(spec, plant), EpisodeCursor(spec, plant)

    def detour(c: EpisodeCursor) -> None:
        if c.k % 100 == 50:
            _branch_off(c, other, ("TB2", "TC3"), 40)

    got = _joints(trunk, detour)
    assert trunk.k == ref.ticks and trunk.failed == (not ref.success)
    assert np.array_equal(got, ref.signals["joint_pos"])  # the gated single-leg motion too


def test_a_branch_with_the_same_controller_and_future_repeats_the_episode(plant):
    spec = EpisodeSpec("sim-tilt", 1001, 1.5, "platform", controller="TC1")
    ref = run_episode(spec, plant=plant)
    trunk, other = EpisodeCursor(spec, plant), EpisodeCursor(spec, plant)
    for _ in range(120):
        trunk.advance()
    saved = trunk.save()
    other.load(saved, "TC1")
    same = _joints(other)
    assert np.array_equal(same, ref.signals["joint_pos"][120:])
    other.load(saved, "TB2")
    changed = _joints(other)
    assert not np.array_equal(changed[:50], same[:50])
    other.load(saved, "TC1", branch(trunk.traj, 120, np.random.default_rng(0)))
    assert not np.array_equal(_joints(other)[-50:], same[-50:])


def test_only_balance_controllers_run_in_a_cursor(plant):
    with pytest.raises(ValueError, match="balance controllers"):
        EpisodeCursor(EpisodeSpec("static", 0, 0.1, controller="fixed"), plant)
    cursor = EpisodeCursor(EpisodeSpec("static", 0, 0.01, controller="TC1"), plant)
    while not cursor.done:
        cursor.advance()
    with pytest.raises(RuntimeError, match="over"):
        cursor.advance()


@pytest.mark.parametrize("motion", ["single", "stepping"])
def test_long_detours_through_lift_offs_leave_the_trunk_bit_identical(plant, motion):
    # A detour that lifts a foot and sets it down again changes pybullet's broadphase pairs;
    # the trunk, restored after it, must still step exactly as the episode alone does.
    spec = EpisodeSpec("sim-tilt", 1002, 3.0, "platform", controller="TC1", motion=motion)
    ref = run_episode(spec, plant=plant)
    trunk, other = EpisodeCursor(spec, plant), EpisodeCursor(spec, plant)
    ft = []  # the trunk's F/T readings, ticks 0 to n − 1 (the first sign of a disturbed step)

    def detour(c: EpisodeCursor) -> None:
        ft.append(c.reading.ft.copy())
        if c.k in (20, 60):
            _branch_off(c, other, ("FC1",), None)  # to the episode's end or a fall

    got = _joints(trunk, detour)
    assert trunk.k == ref.ticks and trunk.failed == (not ref.success)
    assert np.array_equal(got, ref.signals["joint_pos"])
    assert np.array_equal(np.array(ft), ref.signals["ft"][: len(ft)])
