"""The estimator against the real plant (no mocks), and its filters on signals with known answers.

Measured here (pybullet plant, sensor noise on, seed 0, table9-row1 with the calibrated platform
impacts, 6 s; the stiff robot rocks on its soles by up to ~1° at each impact). RMS errors:

vs truth in the platform-axes support frame (true platform pose; what the brief asks):
    CoM x/y/z 1.5 / 0.4 / 0.3 mm, CoM velocity 2.0 / 0.4 / 0.4 cm/s, ZMP 0.16 / 0.30 mm,
    torso 1.6 / 0.4 / 0.4 mm, torso attitude (IMU filter, world) 0.08°,
    torso rate 0.0021 / 0.0024 / 0.0029 rad/s (gyro noise 0.002), gyro bias within 0.7 mrad/s.
vs truth in the support frame carried by the true reference sole (what x defines: flat-foot
rows, the flip in its own rows):
    CoM 0.11 / 0.06 / 0.03 mm, CoM velocity 0.42 / 0.37 / 0.05 cm/s, ZMP 0.14 / 0.20 mm,
    torso 0.11 / 0.03 / 0.04 mm and 0.004 / 0.014 / 0.006°, swing foot 5 µm / 0.005°,
    force 0.76 N, moment 0.32 / 0.32 / 0.05 N·m (the 0.5 N F/T force noise on the ~0.45 m
    lever to the CoM), flip 0.02 / 0.03°, joint rate 0.014 rad/s (worst joint, vibration).
Fast 25° tilts that tip the robot: flip within 0.09° of truth up to 20°, attitude within 0.07°.
The CoM-velocity gap between the two frames is the rocking, which x keeps in the flip rows.
Per tick: ~120 µs CPU alone, ~210–250 µs interleaved with pybullet on this shared 2-core box.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from gss.episode.spec import episode_rngs
from gss.estimation import (
    GROUPS,
    Differentiator,
    Estimator,
    EstimatorConfig,
    LipmFilter,
    index,
)
from gss.estimation.attitude import AttitudeFilter, small_inverse
from gss.estimation.com_filter import lipm_transition
from platform_sim.impacts import ImpactConfig
from platform_sim.motion import generate_motion
from robot_io.frames import euler321_matrix, euler_rates_to_angular_velocity
from robot_io.plant_types import SensorReading
from robot_io.pybullet_plant import PlantConfig, PybulletPlant

DT = 0.005
Z6 = np.zeros(6)
SKIP = 20  # ticks of filter start-up left out of the rms


def _rms(err: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(err)[SKIP:] ** 2, axis=axis))


def _run(plant, est, pose, vel, acc, push=None, stop_flip_deg=None, seed=0) -> dict:
    """Step the plant holding the nominal posture; record x, estimator state and truth."""
    kin = plant.kin.with_own_data()  # own pinocchio data for the truth momentum
    rec = {
        k: []
        for k in (
            "x",
            "att",
            "rate",
            "weight",
            "cost",
            "reading",
            "base_pos",
            "base_quat",
            "ang_vel",
            "joint_pos",
            "com",
            "com_vel",
            "zmp",
            "flip",
            "sole_pos",
            "sole_rot",
            "hg",
        )
    }
    reading = plant.reset(seed, platform_pose=pose[0])
    for k in range(len(pose)):
        if k > 0:
            reading = plant.step(
                plant.nominal_posture,
                None,
                pose[k],
                vel[k],
                acc[k],
                None if push is None else push[k - 1],
            )
        t0, c0 = time.perf_counter(), time.thread_time()
        x = (
            est.update(reading, pose[k], vel[k], acc[k])
            if k
            else est.reset((pose[0], vel[0], acc[0]), ("L", "R"), reading=reading)
        )
        rec["cost"].append((time.perf_counter() - t0, time.thread_time() - c0))
        t = plant.truth
        q = kin.configuration(t.base_pos, t.base_quat, t.joint_pos)
        v = kin.velocity(t.base_quat, t.base_lin_vel, t.base_ang_vel, t.joint_vel)
        pin.computeCentroidalMomentum(kin.model, kin.data, q, v)
        for key, val in (
            ("x", x),
            ("att", est.torso_rotation.copy()),
            ("rate", est.torso_rate),
            ("weight", est.kinematic_weight),
            ("reading", reading),
            ("base_pos", t.base_pos),
            ("base_quat", t.base_quat),
            ("ang_vel", t.base_ang_vel),
            ("joint_pos", t.joint_pos),
            ("com", t.com),
            ("com_vel", t.com_vel),
            ("zmp", t.zmp),
            ("flip", t.flip),
            ("sole_pos", t.sole_pos),
            ("sole_rot", t.sole_rot),
            ("hg", kin.data.hg.angular.copy()),
        ):
            rec[key].append(val)
        if t.failed or (stop_flip_deg and np.degrees(np.abs(t.flip).max()) > stop_flip_deg):
            break
    out = {k: (v if k == "reading" else np.array(v)) for k, v in rec.items()}
    n = len(out["x"])
    out.update(pose=pose[:n], vel=vel[:n], acc=acc[:n], mass=est.mass)
    return out


def _truth_in_platform_frame(r: dict) -> dict:
    """Truth in Σ_S with platform axes at the nominal support centre (true platform pose)."""
    rp = euler321_matrix(r["pose"][:, 3:])
    pp = r["pose"][:, :3]
    centre = ((r["sole_pos"][0] - pp[0]) @ rp[0]).mean(axis=0)
    centre[2] = 0.0
    origin = pp + rp @ centre
    w = euler_rates_to_angular_velocity(r["pose"][:, 3:], r["vel"][:, 3:])
    rb = Rotation.from_quat(r["base_quat"]).as_matrix()

    def to_s(v):
        return np.einsum("kji,kj->ki", rp, v)

    return {
        "com": to_s(r["com"] - origin),
        "com_vel": to_s(r["com_vel"] - r["vel"][:, :3] - np.cross(w, r["com"] - pp)),
        "zmp": to_s(r["zmp"] - origin)[:, :2],
        "torso": to_s(r["base_pos"] - origin),
        "torso_rot": np.einsum("kji,kjl->kil", rp, rb),
        "force": to_s(r["mass"] * np.gradient(r["com_vel"], DT, axis=0)),
    }


def _truth_in_sole_frame(r: dict) -> dict:
    """Truth in Σ_S carried rigidly by the true reference (left) sole from its tick-0 pose."""
    rp0 = euler321_matrix(r["pose"][0, 3:])
    centre = ((r["sole_pos"][0] - r["pose"][0, :3]) @ rp0).mean(axis=0)
    centre[2] = 0.0
    r_ref, p_ref = r["sole_rot"][:, 0], r["sole_pos"][:, 0]
    r_ref_s = r_ref[0].T @ rp0
    p_ref_s = r_ref[0].T @ (r["pose"][0, :3] + rp0 @ centre - p_ref[0])
    r_ws = r_ref @ r_ref_s
    origin = p_ref + np.einsum("kij,j->ki", r_ref, p_ref_s)

    def to_s(v):
        return np.einsum("kji,kj->ki", r_ws, v)

    rb = Rotation.from_quat(r["base_quat"]).as_matrix()
    com = to_s(r["com"] - origin)
    # Centroidal momentum rate by differences: the tick-averaged contact moment is ΔL / Δt.
    hg_rate = np.diff(r["hg"], axis=0, prepend=r["hg"][:1]) / DT
    f_avg = r["mass"] * np.diff(r["com_vel"], axis=0, prepend=r["com_vel"][:1]) / DT
    return {
        "com": com,
        "com_vel": np.gradient(com, DT, axis=0),
        "zmp": to_s(r["zmp"] - origin)[:, :2],
        "torso": to_s(r["base_pos"] - origin),
        "torso_rot": np.einsum("kji,kjl->kil", r_ws, rb),
        "force": to_s(f_avg),
        "moment": to_s(hg_rate),
    }


def _angle_err_deg(est_rot: np.ndarray, true_rot: np.ndarray) -> np.ndarray:
    rel = np.einsum("kji,kjl->kil", est_rot, true_rot)
    return np.degrees(np.linalg.norm(Rotation.from_matrix(rel).as_rotvec(), axis=1))


def _euler(rot: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(rot).as_euler("ZYX")[:, ::-1]


@pytest.fixture(scope="module")
def perturbed():
    rngs = episode_rngs(0)
    traj = generate_motion("table9-row1", rngs["platform"], 6.0, DT, ImpactConfig("platform"))
    with PybulletPlant(PlantConfig(sensor_noise=True)) as plant:
        est = Estimator(plant.params)
        rec = _run(plant, est, traj.pose, traj.vel, traj.acc, traj.push, seed=rngs["sensors"])
        rec["bias_err"] = est.gyro_bias - plant.sensor_model.gyro_bias  # the plant's private truth
        rec["faults"] = dict(est.fault_counts)
    assert len(rec["x"]) == len(traj), "the stiff robot should survive table9-row1 (seed 0)"
    return rec


def test_com_zmp_and_torso_against_truth_in_platform_frame(perturbed):
    r, t = perturbed, _truth_in_platform_frame(perturbed)
    x = r["x"]
    com = _rms(x[:, GROUPS["com"]] - t["com"])
    com_vel = _rms(x[:, GROUPS["dcom"]] - t["com_vel"])
    zmp = _rms(x[:, GROUPS["zmp"]] - t["zmp"])
    torso = _rms(x[:, GROUPS["torso"]][:, :3] - t["torso"])
    att = _rms(
        _angle_err_deg(
            r["att"], np.einsum("kij,kjl->kil", euler321_matrix(r["pose"][:, 3:]), t["torso_rot"])
        )
    )
    print(
        f"\nplatform frame rms: CoM {com * 1e3} mm, CoM vel {com_vel * 100} cm/s, "
        f"ZMP {zmp * 1e3} mm, torso {torso * 1e3} mm, attitude {att:.3f} deg"
    )
    assert np.all(com < 5e-3), com  # measured 1.4 / 0.4 / 0.3 mm
    assert np.all(com_vel < 0.03), com_vel  # measured 1.9 / 0.4 / 0.4 cm/s
    assert np.all(zmp < 2e-3), zmp  # measured 0.2 / 0.3 mm
    assert np.all(torso < 5e-3), torso  # measured 1.5 / 0.4 / 0.4 mm
    assert att < 0.5  # measured 0.1°


def test_flat_foot_rows_against_truth_in_the_sole_carried_support_frame(perturbed):
    r, t = perturbed, _truth_in_sole_frame(perturbed)
    x = r["x"]
    com = _rms(x[:, GROUPS["com"]] - t["com"])
    com_vel = _rms(x[:, GROUPS["dcom"]] - t["com_vel"])
    zmp = _rms(x[:, GROUPS["zmp"]] - t["zmp"])
    torso = _rms(x[:, GROUPS["torso"]][:, :3] - t["torso"])
    torso_ang = np.degrees(_rms(x[:, GROUPS["torso"]][:, 3:] - _euler(t["torso_rot"])))
    force = _rms(x[:, GROUPS["force"]] - t["force"])
    moment = _rms(x[:, GROUPS["moment"]] - t["moment"])
    print(
        f"\nsole frame rms: CoM {com * 1e3} mm, CoM vel {com_vel * 100} cm/s, ZMP {zmp * 1e3} "
        f"mm, torso {torso * 1e3} mm / {torso_ang} deg, F {force} N, M {moment} N m"
    )
    assert np.all(com < 1e-3), com  # measured 0.12 / 0.06 / 0.03 mm
    assert np.all(com_vel < 0.01), com_vel  # measured 0.45 / 0.41 / 0.05 cm/s
    assert np.all(zmp < 1e-3), zmp  # measured 0.16 / 0.23 mm
    assert np.all(torso < 1e-3) and np.all(torso_ang < 0.1), (torso, torso_ang)
    assert np.all(force < 1.5), force  # measured 0.8 N: the F/T noise (0.5 N per foot)
    assert np.all(moment[:2] < 0.6) and moment[2] < 0.2, moment  # measured 0.32 / 0.32 / 0.05


def test_torso_attitude_rate_gyro_bias_and_flip(perturbed):
    r = perturbed
    rate = _rms(r["rate"] - r["ang_vel"])
    flip = np.degrees(_rms(r["x"][:, GROUPS["flip"]] - r["flip"]))
    print(f"\ntorso rate rms {rate} rad/s, flip rms {flip} deg, bias error {r['bias_err']}")
    assert np.all(rate < 0.01), rate  # measured 0.0021 / 0.0023 / 0.0027 (gyro noise 0.002)
    assert np.all(np.abs(r["bias_err"]) < 2e-3)  # true bias up to 0.017 rad/s
    assert np.all(flip < 0.2), flip  # measured 0.02 / 0.04°; truth reaches ~1° at impacts
    assert r["weight"].min() == 0.0 and np.median(r["weight"]) > 0.9  # impacts gate it off


def test_joint_swing_foot_and_platform_rows(perturbed):
    r, x = perturbed, perturbed["x"]
    # Joint truth: differences of the true angles. pybullet's reported joint velocity is not the
    # derivative of its joint angle under position servos (measured: ankles ~10–25 % off).
    theta = r["joint_pos"]
    dtheta = np.gradient(theta, DT, axis=0)
    e_th = _rms(x[:, GROUPS["theta"]] - theta).max()
    e_dth = _rms(x[:, GROUPS["dtheta"]] - dtheta).max()
    print(f"\njoint rms: angle {e_th:.2e} rad, rate {e_dth:.4f} rad/s (worst joint)")
    assert e_th < 1e-5  # quantisation 2.5 µrad
    assert e_dth < 0.03, e_dth  # measured 0.014 rad/s; the ankles vibrate at ~0.025 rad/s rms
    # Swing foot (the right sole in double stance) relative to the torso.
    rb = Rotation.from_quat(r["base_quat"]).as_matrix()
    foot = np.einsum("kji,kj->ki", rb, r["sole_pos"][:, 1] - r["base_pos"])
    foot_rot = np.einsum("kji,kjl->kil", rb, r["sole_rot"][:, 1])
    foot_err = (
        _rms(x[:, GROUPS["foot"]][:, :3] - foot),
        np.degrees(_rms(x[:, GROUPS["foot"]][:, 3:] - _euler(foot_rot))),
    )
    print(f"swing foot rms: {foot_err[0] * 1e3} mm, {foot_err[1]} deg")
    assert np.all(foot_err[0] < 2e-4) and np.all(foot_err[1] < 0.05)
    # The platform rows are the platform's published state, unchanged.
    np.testing.assert_array_equal(x[:, GROUPS["platform"]], r["pose"])
    np.testing.assert_array_equal(x[:, GROUPS["dplatform"]], r["vel"])
    np.testing.assert_array_equal(x[:, GROUPS["ddplatform"]], r["acc"])
    assert np.isfinite(x).all() and not any(r["faults"].values())


def test_per_tick_cost_is_measured(perturbed):
    """Budget: well under 0.3 ms (a benchmark figure, so only a loose regression bound here)."""
    wall, cpu = (np.array(perturbed["cost"][SKIP:]) * 1e6).T
    print(
        f"\nestimator update: wall median {np.median(wall):.0f} µs (p90 "
        f"{np.percentile(wall, 90):.0f}), CPU median {np.median(cpu):.0f} µs"
    )
    assert np.median(cpu) < 1000.0  # measured 210–250 µs CPU here, ~120 µs without pybullet


@pytest.mark.parametrize("axis", [4, 3], ids=["pitch", "roll"])
def test_flip_is_tracked_while_the_stiff_robot_tips(axis):
    """A 25° tilt in 1 s tips the stiff robot (limit ≈ 11–13°); follow the flip up to 20°."""
    t = np.arange(0, 500) * DT
    s = np.clip((t - 0.2) / 1.0, 0.0, 1.0)
    inside = (t > 0.2) & (t < 1.2)
    amp = np.radians(25)
    pose, vel, acc = np.zeros((len(t), 6)), np.zeros((len(t), 6)), np.zeros((len(t), 6))
    pose[:, axis] = amp * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    vel[:, axis] = np.where(inside, amp * (1 - np.cos(2 * np.pi * s)), 0.0)
    acc[:, axis] = np.where(inside, 2 * np.pi * amp * np.sin(2 * np.pi * s), 0.0)
    with PybulletPlant(PlantConfig(sensor_noise=True)) as plant:
        r = _run(plant, Estimator(plant.params), pose, vel, acc, stop_flip_deg=20.0, seed=5)
    true_flip = np.degrees(r["flip"])
    est_flip = np.degrees(r["x"][:, GROUPS["flip"]])
    assert np.abs(true_flip).max() > 20.0, "the foot did not tip: the test proves nothing"
    err = est_flip - true_flip
    att = _angle_err_deg(r["att"], Rotation.from_quat(r["base_quat"]).as_matrix())
    print(
        f"\nflip error up to 20°: rms {_rms(err)}, max {np.abs(err).max(axis=0)} deg; "
        f"attitude max {att.max():.3f} deg"
    )
    assert np.abs(err).max() < 2.0  # measured ≤ 0.15°
    assert att.max() < 0.5  # the gyro carries the attitude while the flat-foot model is wrong
    assert r["weight"][-1] == 0.0  # the kinematic attitude is switched off during the flip


def test_the_plant_truth_and_the_estimator_each_own_a_pinocchio_data():
    """One Model, one Data per consumer: the plant's truth passes and the estimator's passes
    never write into each other's Data, whatever order they run in."""
    with PybulletPlant(PlantConfig(sensor_noise=False)) as plant:
        est = Estimator(plant.kin, plant.config.control_dt)
        reading = plant.reset(4)
        alone = Estimator(plant.params, plant.config.control_dt)
        x = est.reset(None, reading=reading)
        truth_kin = plant._truth_kin
        assert est.kin.model is plant.kin.model is truth_kin.model
        datas = (plant.kin.data, truth_kin.data, est.kin.data, est._data)
        assert len({id(d) for d in datas}) == 3 and est._data is est.kin.data
        assert np.array_equal(x, alone.reset(None, reading=reading))
        est.update(plant.step(plant.nominal_posture, None, Z6, Z6, Z6), Z6, Z6, Z6)
        # The estimator's pass (CoM in the torso frame) came last and left the truth's alone.
        np.testing.assert_array_equal(truth_kin.data.com[0], plant.truth.com)
        assert not np.allclose(est.kin.data.com[0], plant.truth.com)


def test_non_finite_sensor_and_platform_values_keep_the_last_good_estimate():
    with PybulletPlant(PlantConfig(sensor_noise=True)) as plant:
        readings = [plant.reset(2)]
        for _ in range(120):
            readings.append(plant.step(plant.nominal_posture, None, Z6, Z6, Z6))
    clean, dirty = Estimator(), Estimator()
    xs_clean, xs_dirty = [], []
    for k, rd in enumerate(readings):
        pose = Z6.copy()
        bad = SensorReading(
            rd.tick, rd.sim_time, rd.joint_pos.copy(), rd.gyro.copy(), rd.accel.copy(), rd.ft.copy()
        )
        if 40 <= k < 45:
            bad.gyro[1] = np.nan
        if k == 50:
            bad.joint_pos[3] = np.inf
        if k == 60:
            bad.ft[0, 2] = np.nan
        if k == 70:
            pose[4] = np.nan
        xs_clean.append(clean.update(rd, Z6, Z6, Z6))
        xs_dirty.append(dirty.update(bad, pose, Z6, Z6))
        assert np.isfinite(xs_dirty[-1]).all(), k
    assert dirty.fault_counts == {"joint_pos": 1, "gyro": 5, "ft": 1, "platform": 1, "state": 0}
    diff = np.abs(np.array(xs_dirty) - np.array(xs_clean))
    assert diff[-1, GROUPS["com"]].max() < 1e-4 and diff[-1, GROUPS["flip"]].max() < 1e-3
    assert diff[:, GROUPS["theta"]].max() < 0.01  # a held encoder value, not a jump


def test_input_layouts_and_stance_change(perturbed):
    readings = perturbed["reading"][:80]
    pose, vel, acc = perturbed["pose"], perturbed["vel"], perturbed["acc"]
    ests = [Estimator() for _ in range(2)]
    for k, rd in enumerate(readings):
        mapping = {
            "joint_pos": rd.joint_pos,
            "gyro": rd.gyro,
            "ft_left": rd.ft[0],
            "ft_right": rd.ft[1],
        }
        xs = [
            e.update(inp, pose[k], vel[k], acc[k])
            for e, inp in zip(ests, (rd, mapping), strict=True)
        ]
        np.testing.assert_allclose(xs[1], xs[0], atol=1e-12)
    # Single stance on the left foot: Σ_S moves to the left sole centre (half the hip width
    # sideways), and the filters move with it, so no rate spike appears.
    est = ests[0]
    y_before = est.x[index("torso.y")]
    est.update(perturbed["reading"][80], pose[80], vel[80], acc[80], stance=("L",))
    y_after = est.x[index("torso.y")]
    assert y_after - y_before == pytest.approx(-est.params.hip_width / 2, abs=2e-3)
    assert abs(est.x[index("dtorso.y")]) < 0.02
    assert abs(est.x[index("dcom.y")]) < 0.02
    assert est.support_zone.vertices.shape == (4, 2)


def test_fixed_gain_kalman_steps_match_the_full_filters(perturbed):
    """The steady-state shortcut (most ticks) must not change the estimates materially."""
    fast, full = Estimator(), Estimator(config=EstimatorConfig(steady_state_gains=False))
    xs = []
    for k, rd in enumerate(perturbed["reading"]):
        args = (rd, perturbed["pose"][k], perturbed["vel"][k], perturbed["acc"][k])
        xs.append(fast.update(*args) - full.update(*args))
    diff = np.array(xs)
    assert _rms(diff[:, GROUPS["com"]]).max() < 1e-4
    assert _rms(diff[:, GROUPS["dcom"]]).max() < 2e-3
    assert np.degrees(_rms(diff[:, GROUPS["flip"]])).max() < 0.02
    assert np.abs(fast.gyro_bias - full.gyro_bias).max() < 2e-4


# ------------------------------------------------------------------ filters on known signals


def test_differentiator_tracks_a_quadratic_exactly_and_a_sinusoid_closely():
    t = np.arange(1, 600) * DT
    w = 2 * np.pi * 1.0
    truth = np.stack([0.3 + 0.5 * t - 2.0 * t**2, 0.1 * np.sin(w * t)], axis=1)
    d = Differentiator(2, DT, theta=np.array([0.5, 0.5]))
    d.reset([0.3, 0.0], [0.5, 0.1 * w], [-4.0, 0.0])
    out = np.array([np.concatenate([a.copy() for a in d.update(z)]) for z in truth])
    vel, acc = out[:, 2:4], out[:, 4:6]
    np.testing.assert_allclose(vel[:, 0], 0.5 - 4.0 * t, atol=1e-9)  # a g-h-k has no lag here
    np.testing.assert_allclose(acc[:, 0], -4.0, atol=1e-7)
    v_err = np.abs(vel[:, 1] - 0.1 * w * np.cos(w * t)).max() / (0.1 * w)
    a_err = np.abs(acc[:, 1] + 0.1 * w * w * np.sin(w * t)).max() / (0.1 * w * w)
    assert v_err < 0.01 and a_err < 0.2, (v_err, a_err)  # measured 0.5 %, 13 % at 1 Hz


def test_differentiator_unwraps_angles_and_coasts_over_nan():
    d = Differentiator(2, DT, theta=0.5, angular=np.array([True, False]))
    rate = 2.0  # rad/s through ±π
    a0 = np.pi - 0.2
    d.reset([a0, 0.0], [rate, 1.0])
    for k in range(1, 100):
        angle = (a0 + rate * k * DT + np.pi) % (2 * np.pi) - np.pi
        lin = np.nan if k == 50 else k * DT
        _, v, _ = d.update(np.array([angle, lin]))
        assert abs(v[0] - rate) < 1e-6 and abs(v[1] - 1.0) < 1e-6, k


def test_lipm_transition_is_the_exact_discretisation():
    omega2, dt = 9.81 / 0.45, DT
    a = np.zeros((4, 4))  # [c, ċ, p, u]: c̈ = ω²(c − p) + u
    a[0, 1] = 1.0
    a[1, 0], a[1, 2], a[1, 3] = omega2, -omega2, 1.0
    phi = expm(a * dt)
    f, g = lipm_transition(omega2, dt)
    np.testing.assert_allclose(f, phi[:3, :3], atol=1e-12)
    np.testing.assert_allclose(g[:, 0], phi[:3, 3], atol=1e-12)


def test_lipm_filter_recovers_velocity_on_a_synthetic_pendulum():
    """A capture-point-stabilised LIPM; noisy c_kin (1 mm) and ZMP (3 mm) measurements."""
    rng = np.random.default_rng(0)
    g, z_c = 9.81, 0.45
    omega2 = g / z_c
    omega = np.sqrt(omega2)
    sub, n = 50, 800  # integrate at 0.1 ms, sample at 5 ms
    h = DT / sub
    c, v = 0.0, 0.0
    cs, vs, ps = [], [], []
    for k in range(n):
        target = 0.03 * np.sin(2 * np.pi * 0.5 * k * DT)
        p = c + v / omega + 1.5 * (c + v / omega - target)  # capture-point feedback
        for _ in range(sub):
            a = omega2 * (c - p)
            c, v = c + v * h + 0.5 * a * h * h, v + a * h
        cs.append(c)
        vs.append(v)
        ps.append(p)
    cs, vs, ps = map(np.array, (cs, vs, ps))
    c_meas = cs + rng.normal(0, 1e-3, n)
    p_meas = ps + rng.normal(0, 3e-3, n)
    lipm = LipmFilter(DT, kinematic_noise=1e-3, zmp_noise=3e-3, accel_noise=0.2, zmp_rate=2.0)
    lipm.reset(np.array([c_meas[0], 0.0]), np.array([p_meas[0], 0.0]))
    vel, pos = [], []
    for k in range(1, n):
        lipm.step(np.array([c_meas[k], 0.0]), np.array([p_meas[k], 0.0]), omega2, np.zeros(2))
        vel.append(lipm.velocity[0])
        pos.append(lipm.position[0])
    err = _rms(np.array(vel) - vs[1:])
    naive = _rms(np.gradient(c_meas, DT)[1:] - vs[1:])
    pos_err = _rms(np.array(pos) - cs[1:])
    print(
        f"\nLIPM velocity rms {err * 100:.2f} cm/s (differentiated c_kin {naive * 100:.2f}), "
        f"position {pos_err * 1e3:.2f} mm"
    )
    assert err < 0.01 and err < naive / 10  # measured 0.29 cm/s vs 14 cm/s
    assert pos_err < 1e-3  # below the 1 mm measurement noise


def test_lipm_filter_y_axis_is_filterpys_arithmetic_bit_for_bit():
    """The y axis reuses the x axis's transition and gain; swapping the axes' inputs must swap
    the outputs exactly, in full and fixed-gain steps, through weight and ω² changes, shift and
    reset (the x axis is filterpy's own predict/update)."""
    rng = np.random.default_rng(11)
    for steady in (True, False):
        a = LipmFilter(DT, steady_state=steady, settle_ticks=5)
        b = LipmFilter(DT, steady_state=steady, settle_ticks=5)
        com0, zmp0 = rng.normal(0, 0.02, 2), rng.normal(0, 0.02, 2)
        a.reset(com0, zmp0)
        b.reset(com0[::-1], zmp0[::-1])
        full = fixed = 0
        for k in range(300):
            c, p, u = rng.normal(0, 0.02, 2), rng.normal(0, 0.02, 2), rng.normal(0, 0.5, 2)
            w_zmp, w_model = (1.0, 1.0) if k % 60 > 20 else (rng.uniform(0.2, 1), rng.uniform(0, 1))
            omega2 = 9.81 / (0.45 + (0.05 if k > 150 else 0.0))
            counted = a._countdown > 0 or not steady
            full, fixed = full + counted, fixed + (not counted)
            a.step(c, p, omega2, u, w_zmp, w_model)
            b.step(c[::-1], p[::-1], omega2, u[::-1], w_zmp, w_model)
            if k == 100:
                d = rng.normal(0, 0.01, 2)
                a.shift(d)
                b.shift(d[::-1])
            if k == 200:
                a.reset(c, p, u)
                b.reset(c[::-1], p[::-1], u[::-1])
            xa, ya = a.states
            xb, yb = b.states
            assert np.array_equal(xa, yb) and np.array_equal(ya, xb), k
        assert full > 50 and (fixed > 50 if steady else fixed == 0)
        np.testing.assert_array_equal(a.position, b.position[::-1])
        np.testing.assert_array_equal(a.velocity, b.velocity[::-1])
        np.testing.assert_array_equal(a.zmp, b.zmp[::-1])


def test_small_inverse_matches_numpy():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3):
        a = rng.normal(size=(n, n))
        spd = a @ a.T + n * np.eye(n)
        np.testing.assert_allclose(small_inverse(spd), np.linalg.inv(spd), rtol=1e-12)


def test_attitude_filter_estimates_the_gyro_bias_from_kinematic_attitudes():
    rng = np.random.default_rng(1)
    bias = np.array([0.01, -0.008, 0.004])
    f = AttitudeFilter(DT, gyro_noise=0.002, bias_sigma=0.01)
    f.reset(np.eye(3))
    rot = np.eye(3)
    for k in range(1000):
        omega = 0.3 * np.array([np.sin(k * DT), np.cos(2 * k * DT), 0.5])
        rot = rot @ pin.exp3(omega * DT)
        f.predict(omega + bias + rng.normal(0, 0.002, 3))
        f.correct(rot @ pin.exp3(rng.normal(0, 1e-3, 3)), 1.0)
    assert np.abs(f.bias - bias).max() < 1e-3
    assert np.degrees(np.linalg.norm(pin.log3(f.rotation.T @ rot))) < 0.1
