"""Fixtures several test modules share."""

from __future__ import annotations

import pytest

from robot_io.kinematics import RobotKinematics


@pytest.fixture(scope="session")
def kin() -> RobotKinematics:
    """The robot's kinematics from the one parameter file and its generated URDF."""
    return RobotKinematics.default()
