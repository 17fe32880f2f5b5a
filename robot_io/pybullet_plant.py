"""The simulated robot plant: GoRoBoT-II in pybullet standing on the moving training platform.

One control tick is 5 ms of physics in 1 ms steps. The platform is a mass-0 body whose pose AND
velocity are set every physics step (with the pose alone, contacts do not see it move). Joints are
position servos with torque limits. The plant publishes sensor readings (what real hardware would
give, with switchable noise) and, on its own channel, ground truth for evaluation only.

Each tick ends with the ground truth (pybullet and the plant's own pinocchio Data), then the
sensor model's reading of it (robot_io.sensor_model), then the failure verdict
(robot_io.failure); the types they hand out live in robot_io.plant_types.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass
from functools import partial

import numpy as np
import pinocchio as pin

from robot_io.quiet import quiet_c_output

with quiet_c_output():  # the build stamp pybullet prints on import
    import pybullet as pb
    from pybullet_utils.bullet_client import BulletClient
from robot_io.contact import SupportZone, flip_angles, zmp_from_wrenches
from robot_io.failure import FailureMonitor
from robot_io.frames import (
    cross3,
    euler321_matrix,
    euler321_quaternion,
    euler_rates_to_angular_velocity,
)
from robot_io.kinematics import RobotKinematics, standing_posture
from robot_io.plant_types import GroundTruth, SensorReading
from robot_io.robot_model import (
    CONTROL_DT,
    JOINT_NAMES,
    LEGS,
    SOLE_JOINTS,
    RobotParams,
    load_params,
    urdf_path,
)
from robot_io.sensor_model import SensorModel

log = logging.getLogger(__name__)


@dataclass
class PlantConfig:
    """Physics and sensor settings of the simulated plant (all with defaults)."""

    physics_dt: float = 0.001
    control_dt: float = CONTROL_DT
    solver_iterations: int = 50
    sensor_noise: bool = True
    friction: float = 1.0
    platform_size: tuple[float, float, float] = (1.6, 1.6, 0.05)
    settle_time: float = 0.3  # s of physics at reset with the platform at rest, before tick 0
    stance: tuple[str, ...] = ("L", "R")

    @property
    def substeps(self) -> int:
        n = round(self.control_dt / self.physics_dt)
        if n < 1 or abs(n * self.physics_dt - self.control_dt) > 1e-12:
            raise ValueError("control_dt must be a whole multiple of physics_dt")
        return n


def _quintic_weights(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Quintic Hermite weights for pose and its s-derivative at s = i/n, i = 0..n-1.

    Columns multiply [p0, v0·T, a0·T², p1, v1·T, a1·T²]; matching pose, velocity and acceleration
    at both tick boundaries keeps the platform's velocity the exact derivative of its pose.
    """
    s = np.arange(n) / n
    basis = np.array(
        [
            [1, 0, 0, -10, 15, -6],
            [0, 1, 0, -6, 8, -3],
            [0, 0, 0.5, -1.5, 1.5, -0.5],
            [0, 0, 0, 10, -15, 6],
            [0, 0, 0, -4, 7, -3],
            [0, 0, 0, 0.5, -1, 0.5],
        ]
    )  # coefficients of s^0..s^5
    powers = s[:, None] ** np.arange(6)
    dpowers = np.zeros_like(powers)
    dpowers[:, 1:] = powers[:, :-1] * np.arange(1, 6)
    return powers @ basis.T, dpowers @ basis.T


@dataclass
class PlantSnapshot:
    """A saved plant state (`PybulletPlant.save`): pybullet's state id and the Python side."""

    state_id: int | None
    attrs: dict  # deep copies of the plant's run state (everything but its world)
    epoch: int = 0  # the plant's reset count when it was taken


class PybulletPlant:
    """The robot on the platform in its own pybullet instance (DIRECT mode, no GUI)."""

    def __init__(
        self,
        config: PlantConfig | None = None,
        params: RobotParams | None = None,
    ) -> None:
        self.config = cfg = config or PlantConfig()
        self.params = params or load_params()
        self.kin = RobotKinematics(self.params)
        self._truth_kin = self.kin.with_own_data()  # no one else's passes touch the truth's Data
        self.nominal_posture = standing_posture(self.kin)
        n = cfg.substeps
        self._w_pose, self._w_dpose = _quintic_weights(n)
        with quiet_c_output():  # its "argv[0]=" on connect
            self._client = BulletClient(connection_mode=pb.DIRECT)
        self._build_world()
        # The world is built: every attribute set from here on, here or while running, is run
        # state, which a snapshot saves whole (`save`), so nothing needs listing by hand.
        self._world = frozenset(vars(self)) | {"_world", "_epoch"}
        self._epoch = 0  # resets so far: a snapshot is valid only within its episode
        self.sensor_model = SensorModel(self.params.sensors, self.params.gravity, cfg.sensor_noise)
        self.failure_monitor = FailureMonitor(cfg.control_dt)
        self.tick = 0
        self.truth: GroundTruth | None = None

    # ------------------------------------------------------------------------------ world

    def _build_world(self) -> None:
        c, cfg = self._client, self.config
        c.resetSimulation()
        c.setGravity(0, 0, -self.params.gravity)
        # Overlapping pairs sorted: a foot that leaves the platform and lands again re-adds its
        # pair at the end of the list, and the solver's order then depends on what ran since
        # a saved state; sorted, a restored state steps as the run that saved it (a fresh
        # world's order is already sorted, so plain episodes are unchanged).
        c.setPhysicsEngineParameter(
            fixedTimeStep=cfg.physics_dt,
            numSolverIterations=cfg.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
        )
        sx, sy, sz = cfg.platform_size
        col = c.createCollisionShape(
            pb.GEOM_BOX,
            halfExtents=[sx / 2, sy / 2, sz / 2],
            collisionFramePosition=[0, 0, -sz / 2],
        )
        vis = c.createVisualShape(
            pb.GEOM_BOX,
            halfExtents=[sx / 2, sy / 2, sz / 2],
            visualFramePosition=[0, 0, -sz / 2],
            rgbaColor=[0.55, 0.5, 0.45, 1],
        )
        # The platform frame O_P is the centre of its top surface (the pivot of the tilt).
        self.platform_id = c.createMultiBody(0.0, col, vis, [0, 0, 0])
        c.changeDynamics(self.platform_id, -1, lateralFriction=cfg.friction)
        self.robot_id = c.loadURDF(
            str(urdf_path()),
            flags=pb.URDF_USE_INERTIA_FROM_FILE,
            useFixedBase=False,
        )
        names = {
            c.getJointInfo(self.robot_id, j)[1].decode(): j
            for j in range(c.getNumJoints(self.robot_id))
        }
        self.joint_ids = [names[n] for n in JOINT_NAMES]
        self.sole_ids = [names[SOLE_JOINTS[leg]] for leg in LEGS]  # joint index = link index
        self._sole_set = set(self.sole_ids)
        self.link_ids = list(names.values())
        for j in self.sole_ids:
            c.enableJointForceTorqueSensor(self.robot_id, j, True)
            c.changeDynamics(self.robot_id, j, lateralFriction=cfg.friction)
        # Disable pybullet's default velocity motors so only our servo commands act.
        c.setJointMotorControlArray(
            self.robot_id, self.joint_ids, pb.VELOCITY_CONTROL, forces=[0.0] * len(JOINT_NAMES)
        )
        self._base_com_local = np.array(c.getDynamicsInfo(self.robot_id, -1)[3])
        # Hot-path calls bound once: BulletClient's attribute lookup costs ~1 µs per call.
        cid = c._client
        self._pb_step = partial(pb.stepSimulation, physicsClientId=cid)
        self._pb_joint_states = partial(pb.getJointStates, physicsClientId=cid)
        self._pb_contacts = partial(pb.getContactPoints, physicsClientId=cid)
        self._pb_reset_pose = partial(pb.resetBasePositionAndOrientation, physicsClientId=cid)
        self._pb_reset_vel = partial(pb.resetBaseVelocity, physicsClientId=cid)
        self._sole_corners = self.params.sole_corners_local()
        imu_offset = np.asarray(self.params.raw["torso"]["imu_offset"])
        self._imu_from_com = imu_offset - self._base_com_local
        self.torso_mass = c.getDynamicsInfo(self.robot_id, -1)[0]

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> PybulletPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------------------ reset

    def reset(
        self,
        seed: int | np.random.Generator,
        platform_pose: np.ndarray | None = None,
        posture: np.ndarray | None = None,
        stance: tuple[str, ...] | None = None,
    ) -> SensorReading:
        """Put the robot in `posture` with its soles flat on the platform, settle, and start.

        The seed (or a generator handed down from the episode seed) drives the sensor noise and
        biases.
        """
        cfg, c = self.config, self._client
        # A world built afresh (about a millisecond): pybullet keeps contact and solver history
        # that its saved states do not cover, and an episode must not depend on the ones run on
        # this plant before it. Snapshots of earlier episodes are void from here.
        self._build_world()
        self._epoch += 1
        self.stance = tuple(stance or cfg.stance)
        if not set(self.stance) <= set(LEGS) or not self.stance:
            raise ValueError(f"stance must be a non-empty subset of {LEGS}, got {self.stance}")
        pose = np.zeros(6) if platform_pose is None else np.asarray(platform_pose, float)
        joints = self.nominal_posture if posture is None else np.asarray(posture, float)
        self._set_platform(pose, np.zeros(6))
        self._place_robot(pose, joints)
        self._command_pos = joints.copy()
        self._command_vel = np.zeros(len(JOINT_NAMES))
        self._apply_command()
        self._platform_prev = (pose.copy(), np.zeros(6), np.zeros(6))
        for _ in range(round(cfg.settle_time / cfg.physics_dt)):
            c.stepSimulation()
        self.tick = 0
        self.sim_time = 0.0
        self.failure_monitor.reset()
        self._push = np.zeros(3)
        self._pushing = False
        self.sensor_model.reset(seed, self._imu_velocity())
        self._nominal_corners = self._stance_corners_platform()
        self._support = SupportZone(self._nominal_corners[:, :2])
        ft_sum, zmp_acc = self._physics_step_readings()
        return self._finish_tick(ft_sum, zmp_acc, nsteps=1, dt_vel=cfg.physics_dt)

    def _place_robot(self, platform_pose: np.ndarray, joints: np.ndarray) -> None:
        """Torso upright relative to the platform, midpoint of the soles on the platform pivot."""
        c, kin = self._client, self.kin
        q0 = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints)
        soles = kin.sole_poses(q0)
        mid = 0.5 * (soles["L"].translation + soles["R"].translation)
        rot_p = euler321_matrix(platform_pose[3:])
        origin = platform_pose[:3] + rot_p @ (-mid)
        quat = euler321_quaternion(platform_pose[3:])
        c.resetBasePositionAndOrientation(
            self.robot_id, (origin + rot_p @ self._base_com_local).tolist(), quat.tolist()
        )
        c.resetBaseVelocity(self.robot_id, [0, 0, 0], [0, 0, 0])
        for j, a in zip(self.joint_ids, joints, strict=True):
            c.resetJointState(self.robot_id, j, float(a), 0.0)

    # ------------------------------------------------------------------------------ stepping

    def set_stance(self, stance: tuple[str, ...]) -> None:
        """Change which soles form the support zone (e.g. a foot lifted or landed)."""
        if not set(stance) <= set(LEGS) or not stance:
            raise ValueError(f"stance must be a non-empty subset of {LEGS}, got {stance}")
        self.stance = tuple(stance)
        self._nominal_corners = self._stance_corners_platform()
        self._support = SupportZone(self._nominal_corners[:, :2])

    def step(
        self,
        joint_pos: np.ndarray,
        joint_vel: np.ndarray | None,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        push: np.ndarray | None = None,
    ) -> SensorReading:
        """Advance one control tick: servo to the command while the platform moves to tick k+1.

        `platform_*` is the platform state at the END of this tick; the pose in between is the
        quintic through both ends, so velocity stays the exact derivative of the pose.
        """
        cmd = np.asarray(joint_pos, float)
        if cmd.shape != (len(JOINT_NAMES),) or not np.isfinite(cmd).all():
            raise ValueError("joint position command must be 12 finite values")
        # (np.minimum/np.maximum: np.clip's arithmetic without its wrapper, on every tick)
        self._command_pos = np.minimum(np.maximum(cmd, self.params.lower), self.params.upper)
        if joint_vel is None:
            self._command_vel = np.zeros(len(JOINT_NAMES))
        else:
            vel = np.asarray(joint_vel, float)
            vel = np.where(np.isnan(vel), 0.0, vel)  # a NaN feed-forward is none; ±inf clips
            lim = self.params.max_velocity
            self._command_vel = np.minimum(np.maximum(vel, -lim), lim)
        self._apply_command()
        self._push = np.zeros(3) if push is None else np.asarray(push, float)
        self._pushing = bool(self._push.any())  # asked once a tick, not per physics step
        nxt = (
            np.asarray(platform_pose, float),
            np.asarray(platform_vel, float),
            np.asarray(platform_acc, float),
        )
        poses, vels = self._platform_substeps(self._platform_prev, nxt)
        quats = euler321_quaternion(poses[:, 3:])
        omegas = euler_rates_to_angular_velocity(poses[:, 3:], vels[:, 3:])
        ft_sum = np.zeros((2, 6))
        zmp_acc = np.zeros(4)
        for i in range(self.config.substeps):
            self._drive_platform(poses[i], quats[i], vels[i, :3], omegas[i])
            ft, zc = self._physics_step_readings()
            ft_sum += ft
            zmp_acc += zc
        self._platform_prev = nxt
        self.tick += 1
        self.sim_time = self.tick * self.config.control_dt
        return self._finish_tick(ft_sum, zmp_acc, self.config.substeps, self.config.control_dt)

    def _platform_substeps(self, prev, nxt) -> tuple[np.ndarray, np.ndarray]:
        T = self.config.control_dt
        stack = np.stack(
            [prev[0], prev[1] * T, prev[2] * T * T, nxt[0], nxt[1] * T, nxt[2] * T * T]
        )
        return self._w_pose @ stack, (self._w_dpose @ stack) / T

    def _set_platform(self, pose: np.ndarray, vel: np.ndarray) -> None:
        quat = euler321_quaternion(pose[3:])
        omega = euler_rates_to_angular_velocity(pose[3:], vel[3:])
        self._drive_platform(pose, quat, vel[:3], omega)

    def _drive_platform(
        self, pose: np.ndarray, quat: np.ndarray, lin_vel: np.ndarray, omega: np.ndarray
    ) -> None:
        """Set the platform body's pose and its exact velocity for the next physics step."""
        self._pb_reset_pose(self.platform_id, pose[:3].tolist(), quat.tolist())
        self._pb_reset_vel(self.platform_id, lin_vel.tolist(), omega.tolist())
        self._platform_pose = pose
        self._platform_quat = quat
        self._platform_rot: np.ndarray | None = None

    def _apply_command(self) -> None:
        n = len(JOINT_NAMES)
        self._client.setJointMotorControlArray(
            self.robot_id,
            self.joint_ids,
            pb.POSITION_CONTROL,
            targetPositions=self._command_pos.tolist(),
            targetVelocities=self._command_vel.tolist(),
            forces=self.params.max_torque.tolist(),
            positionGains=[self.params.position_gain] * n,
            velocityGains=[self.params.velocity_gain] * n,
        )

    def _physics_step_readings(self) -> tuple[np.ndarray, np.ndarray]:
        """One physics step; returns the sole F/T readings and the contact ZMP accumulators."""
        c = self._client
        if self._pushing:
            at = c.getBasePositionAndOrientation(self.robot_id)[0]
            c.applyExternalForce(self.robot_id, -1, self._push.tolist(), at, pb.WORLD_FRAME)
        self._pb_step()
        states = self._pb_joint_states(self.robot_id, self.sole_ids)
        # The sensor reports minus the external wrench on the child (sole) link; negate it to get
        # the wrench the platform exerts on the foot.
        ft = -np.array([s[2] for s in states])
        # Σ fn·p and Σ fn over the sole contacts, in Python floats (the same sums numpy's
        # per-contact updates made, at a fraction of their cost: this runs every physics step)
        ax = ay = az = an = 0.0
        bad = False
        soles = self._sole_set
        for cp in self._pb_contacts(self.robot_id, self.platform_id):
            if cp[3] not in soles:
                bad = True
                continue
            fn = cp[9]
            x, y, z = cp[6]
            ax += fn * x
            ay += fn * y
            az += fn * z
            an += fn
        if bad:
            self.failure_monitor.link_contact()
        return ft, np.array([ax, ay, az, an])

    # ------------------------------------------------------------------------------ readings

    def _imu_velocity(self, base: tuple | None = None) -> np.ndarray:
        """The IMU's linear velocity; `base` (linear and angular velocity, rotation) when the
        tick has read them already."""
        if base is None:
            lin, ang = self._client.getBaseVelocity(self.robot_id)
            _, quat = self._client.getBasePositionAndOrientation(self.robot_id)
            rot = np.array(self._client.getMatrixFromQuaternion(quat)).reshape(3, 3)
        else:
            lin, ang, rot = base
        return np.asarray(lin) + cross3(np.asarray(ang), rot @ self._imu_from_com)

    def _sole_poses_world(self) -> tuple[np.ndarray, np.ndarray]:
        c = self._client
        states = c.getLinkStates(self.robot_id, self.sole_ids)
        pos = np.array([s[4] for s in states])
        rot = np.array([c.getMatrixFromQuaternion(s[5]) for s in states]).reshape(-1, 3, 3)
        return pos, rot

    def _platform_rotation(self) -> np.ndarray:
        if self._platform_rot is None:  # once per pose: a tick asks for it several times
            m = self._client.getMatrixFromQuaternion(self._platform_quat)
            self._platform_rot = np.array(m).reshape(3, 3)
        return self._platform_rot

    def _stance_corners_platform(self, pos=None, rot=None) -> np.ndarray:
        if pos is None:
            pos, rot = self._sole_poses_world()
        corners = self._sole_corners
        rot_p = self._platform_rotation()
        out = []
        for i, leg in enumerate(LEGS):
            if leg in self.stance:
                world = pos[i] + corners @ rot[i].T
                out.append((world - self._platform_pose[:3]) @ rot_p)
        return np.concatenate(out)

    def _finish_tick(
        self,
        ft_sum: np.ndarray,
        zmp_acc: np.ndarray,
        nsteps: int,
        dt_vel: float,
        judge: bool = True,
    ) -> SensorReading:
        """End of a tick: ground truth, the sensor model's reading, the failure verdict.

        `ft_sum` and `zmp_acc` are the tick's sums over its `nsteps` physics steps; `dt_vel` is
        the time since the IMU velocity was last read.
        """
        truth, rot, lin = self._ground_truth(zmp_acc, nsteps)
        reading = self.sensor_model.read(
            self.tick,
            self.sim_time,
            truth.joint_pos,
            rot,
            truth.base_ang_vel,
            self._imu_velocity((lin, truth.base_ang_vel, rot)),
            ft_sum / nsteps,
            dt_vel,
        )
        if judge:
            self.failure_monitor.judge(truth.flip, zmp_acc[3] > 0, self.sim_time)
        self.failure_monitor.stamp(truth)
        self.truth = truth
        return reading

    def _ground_truth(
        self, zmp_acc: np.ndarray, nsteps: int
    ) -> tuple[GroundTruth, np.ndarray, tuple]:
        """The simulator's state now (no failure verdict yet), the torso rotation (world ←
        torso) and the base's linear velocity as pybullet gave it (for the IMU)."""
        c, kin = self._client, self._truth_kin
        jstates = c.getJointStates(self.robot_id, self.joint_ids)
        jpos = np.array([s[0] for s in jstates])
        jvel = np.array([s[1] for s in jstates])
        jtau = np.array([s[3] for s in jstates])
        com_pos, quat = c.getBasePositionAndOrientation(self.robot_id)
        lin, ang = c.getBaseVelocity(self.robot_id)
        quat = np.asarray(quat)
        rot = np.array(c.getMatrixFromQuaternion(quat)).reshape(3, 3)
        ang = np.asarray(ang)
        base_pos = np.asarray(com_pos) - rot @ self._base_com_local
        base_vel = np.asarray(lin) - cross3(ang, rot @ self._base_com_local)

        q = kin.configuration(base_pos, quat, jpos)
        v = kin.velocity(quat, base_vel, ang, jvel)
        com = pin.centerOfMass(kin.model, kin.data, q, v)
        com_vel = kin.data.vcom[0].copy()
        zmp = zmp_acc[:3] / zmp_acc[3] if zmp_acc[3] > 0 else np.full(3, np.nan)
        sole_pos, sole_rot = self._sole_poses_world()
        corners_now = self._stance_corners_platform(sole_pos, sole_rot)
        flip = flip_angles(corners_now, self._nominal_corners)
        zone = self._support
        if np.isfinite(zmp).all():
            zmp_plane = (zmp - self._platform_pose[:3]) @ self._platform_rotation()
            margin = zone.margin(zmp_plane[:2])
            zmp_support = zmp_plane[:2] - zone.centre
        else:
            margin = float("nan")
            zmp_support = np.full(2, np.nan)
        truth = GroundTruth(
            tick=self.tick,
            sim_time=self.sim_time,
            base_pos=base_pos,
            base_quat=quat,
            base_lin_vel=base_vel,
            base_ang_vel=ang,
            joint_pos=jpos,
            joint_vel=jvel,
            joint_torque=jtau,
            com=np.asarray(com).copy(),
            com_vel=com_vel,
            zmp=zmp,
            normal_force=float(zmp_acc[3] / nsteps),
            flip=flip,
            support_margin=margin,
            sole_pos=sole_pos,
            sole_rot=sole_rot,
            zmp_support=zmp_support,
            support_extent=zone.extent.copy(),
        )
        return truth, rot, lin

    def refresh_truth(self) -> GroundTruth:
        """Recompute ground truth from the current simulator state without stepping.

        For tools and tests that pose the robot by hand (e.g. tipped onto a sole edge). The
        failure verdict is not judged again; the sensor model still reads (and draws its noise).
        """
        self._finish_tick(np.zeros((2, 6)), np.zeros(4), 1, self.config.physics_dt, judge=False)
        assert self.truth is not None
        return self.truth

    @property
    def failed(self) -> bool:
        return self.failure_monitor.failed

    def measured_zmp(self, reading: SensorReading) -> tuple[np.ndarray, float]:
        """ZMP from the foot F/T readings, using the true sole poses (for tests and truth)."""
        assert self.truth is not None
        rot_p = self._platform_rotation()
        return zmp_from_wrenches(
            self.truth.sole_pos,
            self.truth.sole_rot,
            reading.ft,
            self._platform_pose[:3],
            rot_p[:, 2],
        )

    # ------------------------------------------------------------------------------ snapshots

    def save(self) -> PlantSnapshot:
        """The plant's whole state now (simulator and sensor model), to branch an episode.

        Studies roll several controllers out from one state (`gss check-ranking`); restoring
        the snapshot and stepping with the same commands gives the same trajectory (tested).
        The snapshot holds simulator memory until `discard`.
        """
        run = {name: value for name, value in vars(self).items() if name not in self._world}
        return PlantSnapshot(self._client.saveState(), copy.deepcopy(run), self._epoch)

    def restore(self, snapshot: PlantSnapshot) -> None:
        """Put the plant back in a saved state; the snapshot stays valid for more restores."""
        if snapshot.state_id is None:
            raise ValueError("this plant snapshot has been discarded")
        if snapshot.epoch != self._epoch:
            raise ValueError("this plant snapshot is of an earlier episode (the plant was reset)")
        self._client.restoreState(stateId=snapshot.state_id)
        vars(self).update(copy.deepcopy(snapshot.attrs))
        self._apply_command()  # motor targets are not part of pybullet's saved state

    def discard(self, snapshot: PlantSnapshot) -> None:
        """Free a snapshot's simulator memory."""
        if snapshot.state_id is not None:
            if snapshot.epoch == self._epoch:  # (a reset has freed the others already)
                self._client.removeState(snapshot.state_id)
            snapshot.state_id = None

    @property
    def bullet(self) -> BulletClient:
        """The underlying pybullet client, for tests and tools that add bodies."""
        return self._client


__all__ = ["PlantConfig", "PlantSnapshot", "PybulletPlant"]
