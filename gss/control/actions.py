"""The 35 actions of the action set Q (Eq. 8), in one fixed order shared by every module.

Indices: 12 single-joint accelerations; torso Ẍ_T (6, relative to the stance foot); swing foot
Ẍ_F (6, relative to the torso; in double stance the second sole relative to the first); CoM P̈_C
(3); inertial force F (3) and moment M (3) at the CoM; ZMP x, y (2).
"""

from __future__ import annotations

import numpy as np

from robot_io.robot_model import JOINT_NAMES

POSE_LABELS = ("x", "y", "z", "roll", "pitch", "yaw")
XYZ = ("x", "y", "z")

ACTION_NAMES: tuple[str, ...] = (
    tuple(f"joint_{j}" for j in JOINT_NAMES)
    + tuple(f"torso_{a}" for a in POSE_LABELS)
    + tuple(f"swing_{a}" for a in POSE_LABELS)
    + tuple(f"com_{a}" for a in XYZ)
    + tuple(f"force_{a}" for a in XYZ)
    + tuple(f"moment_{a}" for a in XYZ)
    + ("zmp_x", "zmp_y")
)
N_ACTIONS = len(ACTION_NAMES)  # 35
N_LEVELS = 3  # one formula per action, three parameter levels (Table 6): 105 pairs

JOINT = np.arange(0, 12)
TORSO = np.arange(12, 18)
TORSO_LIN, TORSO_ROT = TORSO[:3], TORSO[3:]
SWING = np.arange(18, 24)
SWING_LIN, SWING_ROT = SWING[:3], SWING[3:]
COM = np.arange(24, 27)
FORCE = np.arange(27, 30)
MOMENT = np.arange(30, 33)
ZMP = np.arange(33, 35)


def action_index(name: str) -> int:
    try:
        return ACTION_NAMES.index(name)
    except ValueError:
        raise ValueError(f"unknown action {name!r}") from None
