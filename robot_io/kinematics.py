"""Pinocchio model of the robot, loaded from the same generated URDF that pybullet loads."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from robot_io.robot_model import (
    JOINT_NAMES,
    SOLE_LINKS,
    RobotParams,
    generate_urdf,
    load_params,
)


@dataclass
class RobotKinematics:
    """A free-flyer pinocchio model with name-based joint indexing.

    Configuration layout (pinocchio's): q = [torso origin xyz, quaternion xyzw, 12 joints in the
    model's order]; `joint_q_idx` maps the toolkit's joint order (JOINT_NAMES) into q, so callers
    never rely on pinocchio's internal ordering.
    """

    params: RobotParams

    @classmethod
    def default(cls) -> RobotKinematics:
        return cls(load_params())

    @cached_property
    def model(self) -> pin.Model:
        return pin.buildModelFromXML(generate_urdf(self.params), pin.JointModelFreeFlyer())

    @cached_property
    def data(self) -> pin.Data:
        return self.model.createData()

    def with_own_data(self) -> RobotKinematics:
        """The same robot and pinocchio Model, with a Data of its own.

        Every pinocchio pass writes into its Data: a consumer whose passes must not interleave
        with another's (the plant's ground truth, the estimator) works on its own instance.
        """
        twin = RobotKinematics(self.params)
        twin.model = self.model  # the cached_property's slot: the Model is read-only, shared
        return twin

    @cached_property
    def joint_q_idx(self) -> np.ndarray:
        return np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in JOINT_NAMES])

    @cached_property
    def joint_v_idx(self) -> np.ndarray:
        return np.array([self.model.joints[self.model.getJointId(n)].idx_v for n in JOINT_NAMES])

    @cached_property
    def sole_frame_ids(self) -> dict[str, int]:
        return {side: self.model.getFrameId(name) for side, name in SOLE_LINKS.items()}

    @property
    def total_mass(self) -> float:
        return float(pin.computeTotalMass(self.model))

    def configuration(
        self, base_pos: np.ndarray, base_quat_xyzw: np.ndarray, joints: np.ndarray
    ) -> np.ndarray:
        """q from the torso origin pose (world) and the 12 joint angles in JOINT_NAMES order."""
        q = np.zeros(self.model.nq)
        q[:3] = base_pos
        q[3:7] = base_quat_xyzw
        q[self.joint_q_idx] = joints
        return q

    def velocity(
        self,
        base_quat_xyzw: np.ndarray,
        base_lin_vel_world: np.ndarray,
        base_ang_vel_world: np.ndarray,
        joint_vel: np.ndarray,
    ) -> np.ndarray:
        """v from world-frame torso-origin velocities (pinocchio wants them in the body frame)."""
        rot = pin.Quaternion(np.asarray(base_quat_xyzw)).toRotationMatrix()
        v = np.zeros(self.model.nv)
        v[:3] = rot.T @ base_lin_vel_world
        v[3:6] = rot.T @ base_ang_vel_world
        v[self.joint_v_idx] = joint_vel
        return v

    def com(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, q).copy()

    def sole_poses(self, q: np.ndarray) -> dict[str, pin.SE3]:
        pin.framesForwardKinematics(self.model, self.data, q)
        return {s: self.data.oMf[f].copy() for s, f in self.sole_frame_ids.items()}

    def joint_mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The 12×12 joint block of the mass matrix, in JOINT_NAMES order."""
        m = pin.crba(self.model, self.data, q)
        m = np.triu(m) + np.triu(m, 1).T
        idx = self.joint_v_idx
        return m[np.ix_(idx, idx)]


def standing_posture(kin: RobotKinematics, knee: float | None = None) -> np.ndarray:
    """Joint angles of the nominal stance: flat feet, upright torso, CoM over the sole centres.

    With the knee bent by `knee`, the ankle pitch is −(hip + knee) so the sole stays parallel to
    the torso; the hip pitch is solved so the CoM lies above the midpoint of the sole centres.
    """
    from scipy.optimize import brentq

    knee = kin.params.posture_knee if knee is None else knee
    names = list(JOINT_NAMES)

    def joints_for(hip: float) -> np.ndarray:
        j = np.zeros(len(names))
        for side in ("L", "R"):
            j[names.index(f"{side}_hip_pitch")] = hip
            j[names.index(f"{side}_knee")] = knee
            j[names.index(f"{side}_ankle_pitch")] = -(hip + knee)
        return j

    def com_ahead_of_soles(hip: float) -> float:
        q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints_for(hip))
        soles = kin.sole_poses(q)
        mid = 0.5 * (soles["L"].translation + soles["R"].translation)
        return float(kin.com(q)[0] - mid[0])

    hip = brentq(com_ahead_of_soles, -1.2, 0.6, xtol=1e-12)
    return joints_for(hip)
