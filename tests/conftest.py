"""Fixtures several test modules share."""

from __future__ import annotations

import pytest

from robot_io.kinematics import RobotKinematics


@pytest.fixture(scope="session")
def kin() -> RobotKinematics:
    """The robot's kinematics from the one parameter file and its generated URDF."""
    return RobotKinematics.default()


def _hold_posture(plant, traj, k: int):
    """The step k → k+1 of a platform trajectory with the nominal posture held (a stiff robot),
    the push of sample k acting during it; the reading of tick k+1."""
    return plant.step(
        plant.nominal_posture,
        None,
        traj.pose[k + 1],
        traj.vel[k + 1],
        traj.acc[k + 1],
        traj.push[k],
    )


@pytest.fixture(scope="session")
def hold_posture():
    """`hold_posture(plant, traj, k)`: one tick of the stiff robot on a platform trajectory."""
    return _hold_posture
