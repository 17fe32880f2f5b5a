"""Real physics of the plant: standing, falling, ZMP, flip angles, platform contact, impacts."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from platform_sim.impacts import IMPACT_WEIGHT_FRACTION, ImpactConfig
from platform_sim.motion import generate_motion
from robot_io.frames import euler321_matrix
from robot_io.plant_types import FAILURE_FLIP, FAILURE_LINK_CONTACT
from robot_io.pybullet_plant import PlantConfig, PybulletPlant

Z6 = np.zeros(6)


@pytest.fixture(scope="module")
def plant():
    p = PybulletPlant(PlantConfig(sensor_noise=False))
    yield p
    p.close()


def _cycloid(t: np.ndarray, t0: float, T: float, amp: float):
    """Rest-to-rest move 0 → amp over [t0, t0+T] with its rate and acceleration."""
    s = np.clip((t - t0) / T, 0.0, 1.0)
    inside = (t > t0) & (t < t0 + T)
    pos = amp * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    vel = np.where(inside, amp / T * (1 - np.cos(2 * np.pi * s)), 0.0)
    acc = np.where(inside, 2 * np.pi * amp / T**2 * np.sin(2 * np.pi * s), 0.0)
    return pos, vel, acc


@pytest.mark.long
def test_fixed_posture_stands_20_s_on_static_platform():
    with PybulletPlant(PlantConfig(sensor_noise=True)) as plant:
        plant.reset(seed=3)
        for _ in range(4000):
            plant.step(plant.nominal_posture, None, Z6, Z6, Z6)
        truth = plant.truth
        assert not truth.failed
        assert truth.sim_time == pytest.approx(20.0)
        assert np.max(np.abs(truth.flip)) < np.radians(0.5)
        assert truth.support_margin > 0.05  # ZMP well inside the support zone
        np.testing.assert_allclose(truth.joint_pos, plant.nominal_posture, atol=np.radians(0.5))


def test_fast_large_tilt_without_balance_control_fails_and_is_detected(plant):
    """A 25° pitch tilt in 1 s tips the stiff robot (static limit ≈ 11–13°)."""
    plant.reset(seed=0)
    dt = plant.config.control_dt
    t = np.arange(1, 801) * dt
    pitch, rate, acc = _cycloid(t, 0.2, 1.0, np.radians(25))
    first_independent = None
    for k in range(len(t)):
        pose, vel, accel = Z6.copy(), Z6.copy(), Z6.copy()
        pose[4], vel[4], accel[4] = pitch[k], rate[k], acc[k]
        plant.step(plant.nominal_posture, None, pose, vel, accel)
        truth = plant.truth
        # Independent ground truth: stance soles relative to the platform, and link contacts.
        rel = euler321_matrix(pose[3:]).T @ truth.sole_rot
        tilt = np.degrees(np.arccos(np.clip(rel[:, 2, 2], -1, 1))).max()
        contacts = plant.bullet.getContactPoints(plant.robot_id, plant.platform_id)
        bad_link = any(c[3] not in plant.sole_ids for c in contacts)
        if first_independent is None and (tilt > 45.0 or bad_link):
            first_independent = truth.sim_time
        if truth.failed and first_independent is not None:
            break
    truth = plant.truth
    assert truth.failed, "the stiff robot should not survive a fast 25° tilt"
    assert truth.failure_code in (FAILURE_FLIP, FAILURE_LINK_CONTACT)
    assert truth.failure_reason
    tilt_at_failure = np.degrees(
        _cycloid(np.array([truth.failure_time]), 0.2, 1.0, np.radians(25))[0][0]
    )
    assert 8.0 < tilt_at_failure <= 25.0
    assert first_independent is not None
    assert abs(truth.failure_time - first_independent) <= 2 * dt


def _zmp_test_motion(plant: PybulletPlant, seconds: float, tilt: bool):
    """Sway the hips and knees while (optionally) tilting the platform gently."""
    dt = plant.config.control_dt
    plant.reset(seed=1)
    base = plant.nominal_posture.copy()
    for k in range(1, round(seconds / dt) + 1):
        t = k * dt
        cmd = base.copy()
        w = 2 * np.pi * 0.6
        cmd[[2, 8]] += 0.05 * np.sin(w * t)  # hip pitch, both legs
        cmd[[3, 9]] += 0.08 * np.sin(w * t)  # knees
        cmd[[4, 10]] -= 0.13 * np.sin(w * t)  # ankles keep the feet flat
        cmd[[1, 7]] += 0.03 * np.sin(2 * np.pi * 0.5 * t)  # hip roll sway
        cmd[[5, 11]] -= 0.03 * np.sin(2 * np.pi * 0.5 * t)
        pose, vel, acc = Z6.copy(), Z6.copy(), Z6.copy()
        if tilt:
            a, wp = np.radians(3), 2 * np.pi * 0.4
            pose[3], vel[3], acc[3] = (
                a * np.sin(wp * t),
                a * wp * np.cos(wp * t),
                -a * wp * wp * np.sin(wp * t),
            )
        reading = plant.step(cmd, None, pose, vel, acc)
        yield k, reading, plant.truth, pose


def test_ft_zmp_matches_contact_point_zmp(plant):
    err, zmps = [], []
    for k, reading, truth, _ in _zmp_test_motion(plant, 3.0, tilt=True):
        assert not truth.failed
        if k > 20:
            zmp_ft, fn = plant.measured_zmp(reading)
            assert fn > 0.5 * plant.params.weight
            err.append(np.linalg.norm(zmp_ft - truth.zmp))
            zmps.append(truth.zmp)
    spread = np.ptp(np.array(zmps), axis=0)
    assert spread[0] > 0.01 and spread[1] > 0.01, "the test motion must move the ZMP"
    rms = np.sqrt(np.mean(np.square(err)))
    print(f"F/T vs contact ZMP rms {rms * 1000:.3f} mm, ZMP spread {spread[:2] * 1000} mm")
    assert rms < 1e-3, f"F/T ZMP vs contact ZMP rms {rms * 1000:.3f} mm"


def test_ft_zmp_matches_pinocchio_centroidal_dynamics(plant):
    """ZMP from the rate of change of momentum about a fixed point (flat static platform)."""
    kin = plant.kin
    m, g = kin.total_mass, plant.params.gravity
    dt = plant.config.control_dt
    prev = None
    err = []
    for k, reading, truth, _ in _zmp_test_motion(plant, 3.0, tilt=False):
        q = kin.configuration(truth.base_pos, truth.base_quat, truth.joint_pos)
        v = kin.velocity(truth.base_quat, truth.base_lin_vel, truth.base_ang_vel, truth.joint_vel)
        h = pin.computeCentroidalMomentum(kin.model, kin.data, q, v)
        c = kin.data.com[0].copy()
        lin, ang = h.linear.copy(), h.angular.copy()
        l_o = ang + np.cross(c, lin)  # angular momentum about the world origin
        if prev is not None and k > 20:
            c0, lin0, l_o0 = prev
            c_mid = 0.5 * (c + c0)
            f = (lin - lin0) / dt - np.array([0, 0, -m * g])
            tau_o = (l_o - l_o0) / dt - np.cross(c_mid, np.array([0, 0, -m * g]))
            zmp_dyn = np.cross([0, 0, 1.0], tau_o) / f[2]
            zmp_ft, _ = plant.measured_zmp(reading)
            err.append(np.linalg.norm(zmp_ft[:2] - zmp_dyn[:2]))
        prev = (c, lin, l_o)
    rms = np.sqrt(np.mean(np.square(err)))
    print(f"F/T vs centroidal ZMP rms {rms * 1000:.3f} mm")
    assert rms < 2e-3, f"F/T ZMP vs centroidal ZMP rms {rms * 1000:.3f} mm"


def test_flip_angle_of_a_foot_tipped_onto_its_edge(plant):
    """Tip the standing robot about the right sole's outer edge; compare with the sole attitude."""
    c = plant.bullet
    plant.reset(seed=0)
    alpha = np.radians(20.0)
    truth = plant.truth
    edge = truth.sole_pos[1] + truth.sole_rot[1] @ np.array([0, -plant.params.sole_width / 2, 0])
    rot = Rotation.from_rotvec([alpha, 0, 0]).as_matrix()
    com, quat = c.getBasePositionAndOrientation(plant.robot_id)
    new_com = edge + rot @ (np.asarray(com) - edge)
    new_rot = rot @ Rotation.from_quat(quat).as_matrix()
    c.resetBasePositionAndOrientation(
        plant.robot_id, new_com.tolist(), Rotation.from_matrix(new_rot).as_quat().tolist()
    )
    truth = plant.refresh_truth()
    assert truth.flip[0] == pytest.approx(alpha, abs=np.radians(1.0))
    assert abs(truth.flip[1]) < np.radians(1.0)
    # Let it fall back: the flip follows the real sole attitude all the way.
    for _ in range(60):
        plant.step(plant.nominal_posture, None, Z6, Z6, Z6)
        truth = plant.truth
        rel = Rotation.from_matrix(truth.sole_rot[1]).as_euler("ZYX")
        assert truth.flip[0] == pytest.approx(rel[2], abs=np.radians(1.0))
        assert truth.flip[1] == pytest.approx(rel[1], abs=np.radians(1.0))


def _add_box(plant: PybulletPlant, xy, friction: float) -> int:
    c = plant.bullet
    half = [0.05, 0.05, 0.05]
    col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
    box = c.createMultiBody(1.0, col, -1, [xy[0], xy[1], 0.05])
    c.changeDynamics(box, -1, lateralFriction=friction)
    return box


def _box_in_platform(plant: PybulletPlant, box: int, pose: np.ndarray) -> np.ndarray:
    pos = np.asarray(plant.bullet.getBasePositionAndOrientation(box)[0])
    return euler321_matrix(pose[3:]).T @ (pos - pose[:3])


def test_box_rides_along_under_horizontal_shake(plant):
    plant.reset(seed=0)
    box = _add_box(plant, (0.6, -0.6), friction=0.6)
    dt = plant.config.control_dt
    w = 2 * np.pi * 2.0
    amp = 0.3 * 9.81 / w**2  # peak acceleration 0.3 g
    start = None
    travel = 0.0
    try:
        for k in range(1, 601):
            t = k * dt
            ramp = min(t / 0.5, 1.0)  # ease in so the shake starts from rest smoothly
            pose, vel, acc = Z6.copy(), Z6.copy(), Z6.copy()
            pose[0] = ramp * amp * (1 - np.cos(w * t))
            vel[0] = ramp * amp * w * np.sin(w * t) + (
                amp / 0.5 * (1 - np.cos(w * t)) if t < 0.5 else 0
            )
            acc[0] = amp * w * w * np.cos(w * t) * ramp
            plant.step(plant.nominal_posture, None, pose, vel, acc)
            rel = _box_in_platform(plant, box, pose)
            if k == 10:
                start = rel
            if k > 10:
                assert np.linalg.norm(rel[:2] - start[:2]) < 2e-3
            world_x = plant.bullet.getBasePositionAndOrientation(box)[0][0]
            travel = max(travel, abs(world_x - 0.6))
        assert travel > 1.5 * amp  # it really moved with the platform in the world
    finally:
        plant.bullet.removeBody(box)


@pytest.mark.parametrize("tilt_deg, slides", [(10.0, False), (22.0, True)])
def test_box_slides_only_beyond_its_friction_angle(plant, tilt_deg, slides):
    """Friction 0.3 (platform 1.0 × box 0.3): friction angle atan(0.3) = 16.7°."""
    plant.reset(seed=0)
    box = _add_box(plant, (0.55, -0.55), friction=0.3)
    dt = plant.config.control_dt
    t = np.arange(1, 401) * dt
    roll, rate, acc = _cycloid(t, 0.1, 0.8, np.radians(tilt_deg))
    try:
        for k in range(len(t)):
            pose, vel, accel = Z6.copy(), Z6.copy(), Z6.copy()
            pose[3], vel[3], accel[3] = roll[k], rate[k], acc[k]
            plant.step(plant.nominal_posture, None, pose, vel, accel)
            if k == 20:
                before = _box_in_platform(plant, box, pose)
        slid = np.linalg.norm(_box_in_platform(plant, box, pose)[:2] - before[:2])
    finally:
        plant.bullet.removeBody(box)
    if slides:
        assert slid > 0.05
    else:
        assert slid < 2e-3


def _contact_force_world(plant: PybulletPlant, reading) -> np.ndarray:
    return np.einsum("kij,kj->i", plant.truth.sole_rot, reading.ft[:, :3])


def test_platform_impact_peak_is_047_weight(plant, hold_posture):
    """Median over 8 impacts (roll and pitch) of the peak contact-force change."""
    weight = plant.params.weight
    peaks = []
    for seed in range(4):
        for axis in (3, 4):
            cfg = ImpactConfig(kind="platform", first_after=0.5, interval=(1.5, 1.5), axes=(axis,))
            traj = generate_motion("static", np.random.default_rng(seed), 2.5, 0.005, cfg)
            plant.reset(seed, platform_pose=traj.pose[0])
            forces = []
            for k in range(len(traj.t) - 1):
                forces.append(_contact_force_world(plant, hold_posture(plant, traj, k)))
            forces = np.array(forces)
            i0 = round(traj.impact_times[0] / 0.005)
            assert traj.impact[i0 + 2] == 1
            before = forces[i0 - 40 : i0].mean(axis=0)
            peaks.append(np.linalg.norm(forces[i0 : i0 + 80] - before, axis=1).max() / weight)
    median = float(np.median(peaks))
    assert median == pytest.approx(IMPACT_WEIGHT_FRACTION, rel=0.2), f"peaks {np.round(peaks, 3)}"


def test_push_impact_force_measured_from_momentum_balance(plant, hold_posture):
    """The push: m c̈ = F_contact + m g + F_push, so F_push is measured from the robot's motion."""
    weight, m = plant.params.weight, plant.kin.total_mass
    cfg = ImpactConfig(kind="push", first_after=0.5, interval=(1.5, 1.5))
    traj = generate_motion("static", np.random.default_rng(5), 1.5, 0.005, cfg)
    plant.reset(0)
    prev_vel = plant.truth.com_vel
    measured = []
    for k in range(len(traj.t) - 1):
        r = hold_posture(plant, traj, k)
        truth = plant.truth
        mc_dd = m * (truth.com_vel - prev_vel) / 0.005
        prev_vel = truth.com_vel
        f_push = mc_dd - _contact_force_world(plant, r) - np.array([0, 0, -weight])
        measured.append(np.linalg.norm(f_push[:2]))
    measured = np.array(measured)
    active = traj.impact[:-1] == 1
    assert active.sum() >= 15
    assert np.median(measured[active]) == pytest.approx(IMPACT_WEIGHT_FRACTION * weight, rel=0.2)
    assert np.median(measured[~active]) < 0.05 * weight
