"""Physics: on the Section 5.1 preset the best teacher of each stance stands where the stiff
posture falls (seeds and times measured with `gss evaluate`; 16-seed screen, seeds from 1000)."""

import numpy as np
import pytest

from gss.control.gating import GateConfig
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec, episode_motion
from gss.motions import STANCE


@pytest.mark.parametrize(
    ("motion", "best", "seed", "duration", "fixed_falls_by"),
    [
        ("double", "TC1", 1010, 3.0, 1.8),  # the stiff posture falls at 1.75 s
        ("single", "TC1", 1010, 2.0, 4.5),  # at 4.4 s: 1.4 s after the 3 s still lead-in
        # Two steps; the stiff posture falls at 1.75 s, TC1 before the swing foot was anchored
        # and the CoM height counted from the feet's centre (docs/motions.md) at 2.6 s.
        ("stepping", "TC1", 1010, 6.0, 1.8),
    ],
)
def test_best_teacher_stands_where_the_stiff_posture_falls(
    motion, best, seed, duration, fixed_falls_by
):
    spec = EpisodeSpec(preset="sim-tilt", seed=seed, duration=duration, motion=motion)
    stiff = run_episode(EpisodeSpec(**{**spec.__dict__, "controller": "fixed"}))
    assert not stiff.success and stiff.failure_time < fixed_falls_by
    teacher = run_episode(EpisodeSpec(**{**spec.__dict__, "controller": best}))
    assert teacher.success, f"{best} fell at {teacher.failure_time} ({teacher.failure_reason})"
    # The summary's lift-off wait is how far the lifts fell behind the plan (the gate's clock
    # only ever holds, at lift-offs); on the stepping seed the second lift waited 4 ticks.
    stance = teacher.signals["stance"]
    lifts = np.flatnonzero((stance[1:] >= 2) & (stance[:-1] < 2)) + 1
    phase = episode_motion(motion, seed, duration).arrays.phase
    single = np.array([len(STANCE[int(p)]) == 1 for p in phase])
    planned = np.flatnonzero(single[1:] & ~single[:-1]) + 1
    assert len(lifts) == len(planned)
    waited = lifts[-1] - planned[-1] if len(lifts) else 0
    assert teacher.summary()["liftoff_wait_s"] == pytest.approx(waited * 0.005)
    assert waited > 0 or motion != "stepping"


def _single(controller: str, preset: str, seed: int, duration: float):
    spec = EpisodeSpec(
        preset=preset, seed=seed, duration=duration, controller=controller, motion="single"
    )
    res = run_episode(spec, estimate=False)
    after = res.signals["t"] >= 3.0  # the platform moves after the 3 s lead-in
    return res, after


def test_fe_holds_its_sole_flat_on_one_leg():
    """FE's six swing-leg rows (F, M) are nearly dependent; solved about zero, the weak
    directions let the free foot drift and the stance sole rocked to −14 mm of margin on a still
    platform. Solved about the tracking selection, it keeps 43 mm (docs/design.md#control-law)."""
    res, after = _single("FE2", "static", 0, 2.0)
    assert res.success
    assert res.signals["support_margin"][after].min() > 0.03


def test_fc_keeps_its_swing_foot_off_a_platform_rolling_up_under_it():
    """Table 9 row 4, seed 1002: FC1 with the CoM's height on the swing foot struck the platform
    with it (126 N on the swing sole) and fell at 6.24 s; holding the foot's height above the
    platform where the foot is, it stands with the swing sole unloaded."""
    res, after = _single("FC1", "table9-row4", 1002, 4.0)
    assert res.success, f"fell at {res.failure_time} ({res.failure_reason})"
    swing_load = res.signals["ft"][after, :, 2].min(axis=1)
    assert swing_load.max() < 15.0


def test_touchdowns_are_timed_from_the_landing_soles_force(kin):
    """On a still platform TC1's feet meet the platform well after the plan's touchdowns: the
    swing rows carry no drift, so the commanded sole is ~1 mm high at the touchdown and the
    double support's closed chain lowers it (docs/design.md#swing-drift). The summary's figure is
    the same as the one read off the recorded stance and F/T loads."""
    res = run_episode(
        EpisodeSpec(preset="static", seed=1000, duration=6.0, controller="TC1", motion="stepping")
    )
    assert res.success
    stance, fz = res.signals["stance"], res.signals["ft"][:, :, 2]
    touch = GateConfig().touch * kin.params.weight
    delays = []
    for k in np.flatnonzero((stance[1:] < 2) & (stance[:-1] >= 2)) + 1:  # single → double
        leg = 1 if stance[k - 1] == 2 else 0  # in the air: R while on L (code 2), else L
        delays.append(int(np.argmax(fz[k:, leg] > touch)))
    assert len(delays) == 2
    assert res.summary()["touchdown_delay_s"] == pytest.approx(np.mean(delays) * 0.005, abs=0.006)
    assert 0.1 < res.touchdown_delay_s < 0.25
