"""Platform motion: limits by construction, exact derivatives, seeding, impacts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from platform_sim import (
    MIN_MOVE_TIME,
    PRESETS,
    ImpactConfig,
    PlatformMotion,
    PlatformPreset,
    PlatformTrajectory,
    draw_schedule,
    generate_motion,
    get_preset,
    unit_pulse,
)
from robot_io.frames import euler_rates_to_angular_acceleration, euler_rates_to_angular_velocity

DT = 1e-3
LONG = 1000.0  # s -> 10^6 + 1 samples per preset
SLACK = 1e-12  # relative float slack on the limits

CUSTOM6 = PlatformPreset(
    "custom-6dof",
    "all six axes moving",
    amplitude=[0.05, 0.04, 0.03, np.deg2rad(10), np.deg2rad(8), np.deg2rad(15)],
    max_vel=[0.10, 0.08, 0.05, np.deg2rad(20), np.deg2rad(20), np.deg2rad(30)],
    max_acc=[0.50, 0.40, 0.30, np.deg2rad(40), np.deg2rad(50), np.deg2rad(60)],
    dwell=(0.0, 0.5),
)
ALL_PRESETS = [*PRESETS.values(), CUSTOM6]
IDS = [p.name for p in ALL_PRESETS]


@pytest.fixture(scope="module", params=ALL_PRESETS, ids=IDS)
def long_run(request) -> tuple[PlatformPreset, PlatformTrajectory]:
    """One 10^6-sample trajectory per preset; pytest groups the tests so one is alive at a time."""
    preset = request.param
    return preset, generate_motion(preset, np.random.default_rng(2024), LONG, DT)


def cycloid_bounds(preset: PlatformPreset) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of jerk and snap of the cycloidal moves, per axis.

    A move with peak acceleration a_p = 2 pi D / T^2 <= max_acc has jerk (2 pi / T) a_p cos and
    snap -(2 pi / T)^2 a_p sin, with T >= MIN_MOVE_TIME.
    """
    w = 2 * np.pi / MIN_MOVE_TIME
    return w * preset.max_acc, w**2 * preset.max_acc


def central(x: np.ndarray, dt: float) -> np.ndarray:
    return (x[2:] - x[:-2]) / (2 * dt)


def check_derivatives(traj: PlatformTrajectory, jerk: np.ndarray, snap: np.ndarray) -> None:
    """Central differences against the analytic vel/acc, with the Taylor error bounds.

    vel: |(x(t+h) - x(t-h)) / 2h - v| <= h^2 / 6 * max|jerk|.
    acc: the jerk of a cycloid jumps at move boundaries, so there the bound is only
    h / 2 * max|jerk| (first order); elsewhere h^2 / 6 * max|snap|. Both are checked: the first
    everywhere, the second on all but the few samples next to a move boundary (2 per boundary,
    about 0.2 % of the samples here; 1 % allowed).
    """
    h = traj.dt
    rnd = 1e-12  # round-off of the differences (|x| ~ 1, eps / h ~ 1e-13)
    err_v = np.abs(central(traj.pose, h) - traj.vel[1:-1])
    err_a = np.abs(central(traj.vel, h) - traj.acc[1:-1])
    assert np.all(err_v <= h**2 / 6 * jerk + rnd), err_v.max(axis=0)
    assert np.all(err_a <= h / 2 * jerk + rnd), err_a.max(axis=0)
    smooth = err_a <= h**2 / 6 * snap + rnd
    frac_rough = 1 - smooth.mean(axis=0)
    assert np.all(frac_rough <= 0.01), frac_rough


def test_limits_hold_at_every_sample(long_run):
    preset, traj = long_run
    assert len(traj) >= 10**6
    for arr, lim in (
        (traj.pose, preset.amplitude),
        (traj.vel, preset.max_vel),
        (traj.acc, preset.max_acc),
    ):
        assert np.all(np.abs(arr) <= lim * (1 + SLACK))


def test_zero_axes_stay_exactly_zero(long_run):
    preset, traj = long_run
    still = preset.amplitude == 0
    for arr in (traj.pose, traj.vel, traj.acc):
        assert np.all(arr[:, still] == 0.0)
    assert not traj.impact.any() and not traj.push.any()


def test_vel_acc_are_derivatives_of_pose(long_run):
    preset, traj = long_run
    check_derivatives(traj, *cycloid_bounds(preset))


def test_motion_covers_the_amplitude(long_run):
    preset, traj = long_run
    ax = preset.moving_axes  # empty for "static"
    assert np.all(traj.pose[:, ax].max(axis=0) >= 0.8 * preset.amplitude[ax])
    assert np.all(traj.pose[:, ax].min(axis=0) <= -0.8 * preset.amplitude[ax])


def test_same_seed_identical_other_seed_different():
    a = generate_motion(CUSTOM6, np.random.default_rng(7), 60.0)
    b = generate_motion(CUSTOM6, np.random.default_rng(7), 60.0)
    c = generate_motion(CUSTOM6, np.random.default_rng(8), 60.0)
    for key in ("t", "pose", "vel", "acc", "impact", "push"):
        assert np.array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.pose, c.pose)
    assert np.all(np.any(a.pose != c.pose, axis=0))  # every axis differs


def test_longer_run_extends_shorter_one():
    cfg = ImpactConfig()
    short = generate_motion("sim-tilt", np.random.default_rng(3), 30.0, impacts=cfg)
    long = generate_motion("sim-tilt", np.random.default_rng(3), 90.0, impacts=cfg)
    n = len(short)
    assert np.array_equal(short.pose, long.pose[:n])
    assert np.array_equal(short.impact, long.impact[:n])


def test_preset_table():
    deg = np.deg2rad
    expected = {
        "sim-tilt": (25, 30, 60),
        "platform-2dof": (20, 40, 60),
        "table9-row1": (7, 10, 20),
        "table9-row2": (14, 15, 30),
        "table9-row3": (20, 20, 40),
        "table9-row4": (20, 25, 60),
    }
    assert set(PRESETS) == {"static", "shake-xy", "jolt-z", "known-answer", *expected}
    assert not PRESETS["static"].amplitude.any()
    for name, (amp, vel, acc) in expected.items():
        p = get_preset(name)
        assert list(p.moving_axes) == [3, 4]
        np.testing.assert_allclose(p.amplitude[3:5], deg(amp))
        np.testing.assert_allclose(p.max_vel[3:5], deg(vel))
        np.testing.assert_allclose(p.max_acc[3:5], deg(acc))
    assert "our choice" in PRESETS["sim-tilt"].description


def test_preset_errors_and_immutability():
    with pytest.raises(ValueError, match="table9-row1"):
        get_preset("nope")
    with pytest.raises(ValueError):
        PlatformPreset("bad", "", np.ones(5), np.ones(5), np.ones(5))
    with pytest.raises(ValueError):
        PlatformPreset("bad", "", np.ones(6), np.zeros(6), np.ones(6))
    with pytest.raises(ValueError):
        PRESETS["sim-tilt"].amplitude[3] = 1.0
    with pytest.raises(ValueError):
        generate_motion("sim-tilt", np.random.default_rng(0), -1.0)


def test_streaming_state_matches_trajectory():
    motion = PlatformMotion("table9-row4", 11, 5.0, impacts=ImpactConfig(kind="push"))
    traj = motion.trajectory
    assert len(motion) == motion.n_samples == 5001
    for k in (0, 1234, 5000):
        s = motion.state(k)
        assert s.t == traj.t[k] and s.impact == bool(traj.impact[k])
        assert np.array_equal(s.pose, traj.pose[k]) and np.array_equal(s.acc, traj.acc[k])
        assert np.array_equal(s.push, traj.push[k])
    with pytest.raises(IndexError):
        motion.state(5001)
    again = PlatformMotion(
        "table9-row4", np.random.default_rng(11), 5.0, impacts=ImpactConfig("push")
    )
    assert np.array_equal(again.trajectory.push, traj.push)


# --- the trajectory's attitude rates ----------------------------------------------------------


def test_trajectory_angular_velocity_matches_rotations():
    traj = generate_motion(CUSTOM6, np.random.default_rng(5), 20.0)
    ang, rate, accel = traj.pose[:, 3:], traj.vel[:, 3:], traj.acc[:, 3:]
    rot = Rotation.from_euler("ZYX", ang[:, ::-1])  # R = Rz(θ3) Ry(θ2) Rx(θ1)
    fd = (rot[2:] * rot[:-2].inv()).as_rotvec() / (2 * traj.dt)
    jerk, _ = cycloid_bounds(CUSTOM6)
    tol = 10 * traj.dt**2 * np.abs(jerk[3:]).sum()  # O(dt^2) Taylor error, all axes summed
    omega = euler_rates_to_angular_velocity(ang, rate)
    np.testing.assert_allclose(omega[1:-1], fd, atol=tol)
    alpha = euler_rates_to_angular_acceleration(ang, rate, accel)
    fd_alpha = central(omega, traj.dt)
    assert np.abs(alpha[1:-1] - fd_alpha).max() <= traj.dt * np.abs(jerk[3:]).sum() * 2


# --- impacts -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def impact_runs() -> dict:
    rng_seed = 99
    preset = get_preset("sim-tilt")
    out = {"none": generate_motion(preset, np.random.default_rng(rng_seed), 300.0)}
    for kind in ("platform", "push"):
        out[kind] = generate_motion(
            preset, np.random.default_rng(rng_seed), 300.0, impacts=ImpactConfig(kind=kind)
        )
    return out


def _expected_marks(t: np.ndarray, times: np.ndarray, length: float) -> np.ndarray:
    k = np.searchsorted(times, t, side="right") - 1
    return ((k >= 0) & (t - times[np.maximum(k, 0)] < length)).astype(np.int8)


@pytest.mark.parametrize("kind", ["platform", "push"])
def test_impact_times_are_seeded(impact_runs, kind):
    cfg = ImpactConfig(kind=kind)
    traj = impact_runs[kind]
    times = traj.impact_times
    assert times.size > 300.0 / cfg.interval[1] - 2
    assert times[0] >= cfg.first_after and times[0] <= cfg.first_after + cfg.interval[0]
    gaps = np.diff(times)
    assert np.all((gaps >= cfg.interval[0]) & (gaps <= cfg.interval[1]))
    assert times[-1] + cfg.active_duration <= traj.t[-1]
    again = draw_schedule(cfg, np.random.default_rng(99).spawn(2)[1], traj.t[-1])
    np.testing.assert_array_equal(again.times, times)
    other = generate_motion("sim-tilt", np.random.default_rng(100), 300.0, impacts=cfg)
    assert not np.array_equal(other.impact_times[:5], times[:5])
    np.testing.assert_array_equal(traj.impact, _expected_marks(traj.t, times, cfg.active_duration))
    assert traj.impact.dtype == np.int8


def test_platform_impact_is_a_rate_pulse(impact_runs):
    cfg = ImpactConfig()
    base, traj = impact_runs["none"], impact_runs["platform"]
    dv = traj.vel - base.vel
    assert np.all(dv[:, [0, 1, 2, 5]] == 0)
    busy = _expected_marks(traj.t, traj.impact_times, cfg.busy_duration).astype(bool)
    assert np.all(dv[~busy] == 0) and np.all(traj.pose[~busy] == base.pose[~busy])
    # during the hold the rate is offset by exactly ±rate_step on one of roll / pitch
    hold = _expected_marks(traj.t, traj.impact_times + cfg.ramp, cfg.hold).astype(bool)
    np.testing.assert_allclose(np.abs(dv[hold, 3:5]).max(axis=1), cfg.rate_step, rtol=1e-9)
    axes_hit = np.abs(dv[hold, 3:5]).argmax(axis=1)
    assert set(axes_hit) == {0, 1}  # both roll and pitch get impacts
    signs = np.sign(dv[hold, 3:5].sum(axis=1))
    assert set(signs) == {-1.0, 1.0}
    # the excursion beyond the amplitude is bounded by the pulse's displacement
    amp = get_preset("sim-tilt").amplitude
    assert np.all(np.abs(traj.pose) <= amp + cfg.rate_step * (cfg.ramp + cfg.hold) + 1e-12)


def test_platform_impact_keeps_derivatives_consistent(impact_runs):
    cfg = ImpactConfig()
    r, dw = cfg.ramp, cfg.rate_step
    jerk, snap = cycloid_bounds(get_preset("sim-tilt"))
    # the pulse's cycloidal ramp: jerk <= 2 pi dw / r^2, snap <= 4 pi^2 dw / r^3 (snap jumps)
    pulse_jerk, pulse_snap = 2 * np.pi * dw / r**2, 4 * np.pi**2 * dw / r**3
    h = impact_runs["platform"].dt
    traj = impact_runs["platform"]
    err_v = np.abs(central(traj.pose, h) - traj.vel[1:-1])
    err_a = np.abs(central(traj.vel, h) - traj.acc[1:-1])
    assert np.all(err_v <= h**2 / 6 * (jerk + pulse_jerk) + 1e-12)
    assert np.all(err_a <= h / 2 * jerk + h**2 / 6 * pulse_snap + 1e-12)


def test_unit_pulse_is_consistent():
    r, hold, rec = 0.02, 0.1, 1.0
    tau = np.arange(-0.01, 1.2, 1e-5)
    p, v, a = unit_pulse(tau, r, hold, rec)
    h = 1e-5
    np.testing.assert_allclose(central(p, h), v[1:-1], atol=1e-6)
    np.testing.assert_allclose(central(v, h), a[1:-1], atol=1e-3 * np.abs(a).max())
    assert p[tau < 0].max() == 0 and p[-1] == 0 and v[-1] == 0
    np.testing.assert_allclose(p[np.searchsorted(tau, 2 * r + hold)], r + hold, rtol=1e-4)
    assert v.max() == 1.0


def test_push_impact(impact_runs):
    cfg = ImpactConfig(kind="push")
    base, traj = impact_runs["none"], impact_runs["push"]
    assert np.array_equal(traj.pose, base.pose) and np.array_equal(traj.acc, base.acc)
    on = traj.impact.astype(bool)
    mag = np.linalg.norm(traj.push, axis=1)
    np.testing.assert_allclose(mag[on], cfg.push_force)
    assert np.all(traj.push[~on] == 0) and np.all(traj.push[:, 2] == 0)
    np.testing.assert_allclose(cfg.push_force, 0.47 * 30 * 9.81)
    heading = np.arctan2(traj.push[on, 1], traj.push[on, 0])
    assert np.ptp(heading) > np.pi  # directions vary


def test_platform_impact_on_static_platform():
    traj = generate_motion("static", np.random.default_rng(1), 20.0, impacts=ImpactConfig())
    assert traj.impact_times.size >= 5
    assert np.all(traj.pose[:, [0, 1, 2, 5]] == 0) and np.abs(traj.vel[:, 3:5]).max() > 0


def test_impact_config_validation():
    with pytest.raises(ValueError):
        ImpactConfig(kind="kick")
    with pytest.raises(ValueError, match="overlap"):
        ImpactConfig(interval=(0.5, 1.0))
    with pytest.raises(ValueError):
        ImpactConfig(ramp=0.0)
