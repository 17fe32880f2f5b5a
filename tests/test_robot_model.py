"""The one URDF: pybullet and pinocchio must describe the same robot (Table 4)."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from importlib import resources

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from pybullet_utils.bullet_client import BulletClient

from robot_io.kinematics import RobotKinematics, standing_posture
from robot_io.robot_model import (
    JOINT_NAMES,
    SOLE_LINKS,
    SensorSpec,
    generate_urdf,
    load_params,
    urdf_path,
)


@pytest.fixture(scope="module")
def kin() -> RobotKinematics:
    return RobotKinematics.default()


@pytest.fixture(scope="module")
def bullet():
    client = BulletClient(connection_mode=pb.DIRECT)
    rid = client.loadURDF(str(urdf_path()), flags=pb.URDF_USE_INERTIA_FROM_FILE)
    names = {client.getJointInfo(rid, j)[1].decode(): j for j in range(client.getNumJoints(rid))}
    yield client, rid, names
    client.disconnect()


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _random_joints(rng: np.random.Generator) -> np.ndarray:
    p = load_params()
    return rng.uniform(p.lower, p.upper)


def test_total_mass_is_30_kg(kin, bullet):
    client, rid, _ = bullet
    masses = [client.getDynamicsInfo(rid, j)[0] for j in range(-1, client.getNumJoints(rid))]
    assert sum(masses) == pytest.approx(30.0, abs=1e-12)
    assert kin.total_mass == pytest.approx(30.0, abs=1e-12)
    assert load_params().weight == pytest.approx(294.3, abs=1e-9)


def test_table4_geometry(kin):
    """Straight legs: sole 513 mm below the hips, hips 125 mm apart, sole centre 30 mm ahead."""
    q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(12))
    soles = kin.sole_poses(q)
    np.testing.assert_allclose(soles["L"].translation, [0.030, 0.0625, -0.513], atol=1e-12)
    np.testing.assert_allclose(soles["R"].translation, [0.030, -0.0625, -0.513], atol=1e-12)
    p = load_params()
    assert p.sole_length == pytest.approx(0.180) and p.sole_width == pytest.approx(0.090)


def test_com_and_sole_frames_agree_for_100_random_configurations(kin, bullet):
    client, rid, names = bullet
    rng = np.random.default_rng(7)
    com_local = np.array(client.getDynamicsInfo(rid, -1)[3])
    n_links = client.getNumJoints(rid)
    masses = np.array([client.getDynamicsInfo(rid, j)[0] for j in range(-1, n_links)])
    for _ in range(100):
        joints = _random_joints(rng)
        base_pos = rng.uniform(-1, 1, 3)
        quat = pin.Quaternion(pin.SE3.Random().rotation).coeffs()  # (x, y, z, w)
        rot = pin.Quaternion(quat).toRotationMatrix()
        client.resetBasePositionAndOrientation(rid, (base_pos + rot @ com_local).tolist(), quat)
        for name, a in zip(JOINT_NAMES, joints, strict=True):
            client.resetJointState(rid, names[name], float(a))
        links = client.getLinkStates(rid, list(range(n_links)), computeForwardKinematics=True)
        com_pb = masses[0] * np.array(client.getBasePositionAndOrientation(rid)[0])
        com_pb += sum(m * np.array(s[0]) for m, s in zip(masses[1:], links, strict=True))
        com_pb /= masses.sum()
        q = kin.configuration(base_pos, quat, joints)
        np.testing.assert_allclose(kin.com(q), com_pb, atol=1e-6)
        for side, pose in kin.sole_poses(q).items():
            state = links[names[SOLE_LINKS[side].replace("sole", "sole_joint")]]
            np.testing.assert_allclose(pose.translation, state[4], atol=1e-6)
            rot_pb = np.array(client.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            np.testing.assert_allclose(pose.rotation, rot_pb, atol=1e-6)


def test_mass_matrix_agrees_for_100_random_configurations(kin, bullet):
    """Full 18×18 matrix, mapped between pybullet's [ω, v_com] and pinocchio's [v, ω] bases."""
    client, rid, names = bullet
    movable = [
        j
        for j in range(client.getNumJoints(rid))
        if client.getJointInfo(rid, j)[2] != pb.JOINT_FIXED
    ]
    com_local = np.array(client.getDynamicsInfo(rid, -1)[3])
    t = np.zeros((18, 18))  # v_pybullet = t @ [v_origin, ω, joints in JOINT_NAMES order]
    t[0:3, 3:6] = np.eye(3)
    t[3:6, 0:3] = np.eye(3)
    t[3:6, 3:6] = -_skew(com_local)
    for i, name in enumerate(JOINT_NAMES):
        t[6 + movable.index(names[name]), 6 + i] = 1
    p = np.zeros((18, 18))  # v_pinocchio = p @ [v_origin, ω, joints in JOINT_NAMES order]
    p[:6, :6] = np.eye(6)
    p[kin.joint_v_idx, 6 + np.arange(12)] = 1
    rng = np.random.default_rng(11)
    pb_order = [JOINT_NAMES.index(n) for n in sorted(JOINT_NAMES, key=lambda n: names[n])]
    for _ in range(100):
        joints = _random_joints(rng)
        m_pb = np.array(client.calculateMassMatrix(rid, joints[pb_order].tolist()))
        q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints)
        m_pin = pin.crba(kin.model, kin.data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        np.testing.assert_allclose(t.T @ m_pb @ t, p.T @ m_pin @ p, atol=1e-9)
        np.testing.assert_allclose(
            kin.joint_mass_matrix(q),
            m_pb[6:, 6:][
                np.ix_(
                    [movable.index(names[n]) for n in JOINT_NAMES],
                    [movable.index(names[n]) for n in JOINT_NAMES],
                )
            ],
            atol=1e-9,
        )


def test_standing_posture_puts_com_over_sole_centres(kin):
    joints = standing_posture(kin)
    q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints)
    soles = kin.sole_poses(q)
    mid = 0.5 * (soles["L"].translation + soles["R"].translation)
    assert kin.com(q)[0] == pytest.approx(mid[0], abs=1e-9)
    for pose in soles.values():
        np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-12)  # flat feet


def test_urdf_is_deterministic_and_written_once():
    assert generate_urdf() == generate_urdf()
    assert urdf_path().read_text() == generate_urdf()


def test_bad_parameter_file_gives_clear_error(tmp_path):
    bad = tmp_path / "robot.toml"
    bad.write_text("name = 'x'\n[torso]\nmass = 1\n")
    with pytest.raises(ValueError, match="missing the key"):
        load_params(bad)
    bad.write_text("name = = 'x'")
    with pytest.raises(ValueError, match="robot parameter file"):
        load_params(bad)


def test_sensor_spec_is_the_parameter_files_sensors_table():
    p = load_params()
    assert p.sensors == SensorSpec(**p.raw["sensors"])
    assert p.sensors.encoder_resolution == pytest.approx(2 * np.pi / (4000 * 4 * 160), rel=1e-4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sensors.gyro_noise = 0.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"gyro_nosie": 0.002}, r"unknown key 'gyro_nosie'; valid: encoder_resolution, "),
        ({"encoder_noise": None}, r"missing the key 'encoder_noise'"),
        ({"accel_noise": -0.1}, r"accel_noise must be a non-negative number, got -0\.1"),
        ({"ft_force_noise": "0.5"}, r"ft_force_noise must be a non-negative number"),
        ({"gyro_noise": float("nan")}, r"gyro_noise must be a non-negative number"),
        ({"gyro_noise": True}, r"gyro_noise must be a non-negative number"),
        ({"encoder_resolution": 0.0}, r"encoder_resolution must be a positive number"),
    ],
)
def test_bad_sensor_table_gives_a_one_line_error(tmp_path, change, message):
    text = (resources.files("robot_io") / "gorobot2.toml").read_text()
    raw = tomllib.loads(text)
    table = {k: v for k, v in {**raw["sensors"], **change}.items() if v is not None}
    with pytest.raises(ValueError, match=message) as err:
        SensorSpec.from_table(table)
    assert "\n" not in str(err.value) and "[sensors]" in str(err.value)
    # The same through the file: the first [sensors] line rewritten.
    value = next(iter(change.values()))
    if isinstance(value, float) and not np.isfinite(value):
        return  # TOML spells nan its own way; the table case above covers it
    body = "\n".join(f"{k} = {json.dumps(v)}" for k, v in table.items())
    start = text.index("[sensors]")
    end = text.index("\n[", start + 1)
    bad = tmp_path / "robot.toml"
    bad.write_text(text[:start] + "[sensors]\n" + body + "\n" + text[end:])
    with pytest.raises(ValueError, match=message):
        load_params(bad)
