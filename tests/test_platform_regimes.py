"""An alternating preset: one regime's motion at a time, each stretch ending on the level platform
at rest (the known-answer benchmark's platform, docs/design.md#known-answer)."""

from __future__ import annotations

import numpy as np
import pytest

from platform_sim import PlatformPreset, generate_motion, get_preset
from platform_sim.futures import branch

KA = get_preset("known-answer")
JOLT, SHAKE = [2], [0, 1]


@pytest.fixture(scope="module")
def runs():
    return [generate_motion(KA, np.random.default_rng(seed), 60.0) for seed in range(12)]


def test_the_regimes_take_turns_and_each_moves_only_its_own_axes(runs):
    assert [r.name for r in KA.regimes] == ["jolt-z", "shake-xy"]
    for traj in runs:
        plan = traj.plan
        starts = plan.regime_starts
        lengths = np.diff(starts)
        assert np.all((lengths >= 4.0) & (lengths <= 6.0))
        assert np.all(np.diff(plan.regime_index) != 0)  # two regimes: strictly in turn
        at = plan.regime_at(traj.t)
        moving = np.abs(traj.vel) > 0
        assert not np.any(moving[at == 0][:, SHAKE]) and not np.any(moving[at == 1][:, JOLT])
        assert moving[at == 0][:, JOLT].any() and moving[at == 1][:, SHAKE].any()
        for i, regime in enumerate(KA.regimes):  # each regime keeps its own preset's limits
            for arr, lim in ((traj.pose, regime.amplitude), (traj.vel, regime.max_vel)):
                assert np.all(np.abs(arr[at == i]) <= lim * (1 + 1e-12))


def test_every_stretch_ends_on_the_level_platform_at_rest(runs):
    for traj in runs:
        for t0 in traj.plan.regime_starts[1:]:
            k = int(np.searchsorted(traj.t, t0))  # the first sample of the next stretch
            if k < len(traj):
                assert not traj.pose[k].any() and not traj.vel[k].any() and not traj.acc[k].any()


def test_the_first_regime_is_drawn_from_the_seed(runs):
    firsts = {int(traj.plan.regime_index[0]) for traj in runs}
    assert firsts == {0, 1}
    again = generate_motion(KA, np.random.default_rng(3), 60.0)
    assert np.array_equal(again.pose, runs[3].pose)
    assert np.array_equal(again.plan.regime_starts, runs[3].plan.regime_starts)


def test_a_plain_preset_has_no_regimes():
    traj = generate_motion("sim-tilt", np.random.default_rng(0), 5.0)
    assert not traj.plan.regime_starts.size
    assert np.all(traj.plan.regime_at(traj.t) == -1)


def test_alternating_presets_are_checked_and_their_futures_refused(runs):
    jolt, shake = KA.regimes
    with pytest.raises(ValueError, match="two or more plain presets"):
        PlatformPreset.alternating("one", "", (jolt,), (4.0, 6.0))
    with pytest.raises(ValueError, match="two or more plain presets"):
        PlatformPreset.alternating("nested", "", (KA, jolt), (4.0, 6.0))
    with pytest.raises(ValueError, match="regime_s"):
        PlatformPreset.alternating("zero", "", (jolt, shake), (0.0, 6.0))
    np.testing.assert_array_equal(KA.amplitude, np.maximum(jolt.amplitude, shake.amplitude))
    assert KA.as_dict()["regimes"] == ["jolt-z", "shake-xy"]
    with pytest.raises(ValueError, match="futures of the alternating preset"):
        branch(runs[0], 100, np.random.default_rng(0))
