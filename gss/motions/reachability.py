"""Static reachability of the standing postures over a platform's tilt range.

On a platform tilted by (roll, pitch) a balanced robot keeps its torso upright and its CoM
above the support centre in the gravity frame, while its stance soles lie flat on the platform.
Whether the legs can do that within their joint limits, with the Table 6 ε neighbourhoods to
spare, decides whether balance control has anything to work with: the first layer's joint
ranges ran out at 15–20° of tilt, well inside the ±25° of the Section 5.1 preset. This module
solves that posture by the exact IK (gss.motions.leg_ik) over a grid of tilts, vectorised, and
returns every joint's distance to its nearer limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gss.motions.leg_ik import IKError, default_kinematics, torso_pose_for_com
from gss.motions.reference import nominal_stance
from robot_io.frames import euler321_matrix
from robot_io.kinematics import RobotKinematics

STANCES = ("double", "single", "touchdown")
SWING_LIFT_M = 0.05  # the hanging foot of single stance: this far above the stance sole, level
UNREACHABLE = -np.pi  # the margin of a posture the legs cannot reach at all


@dataclass(frozen=True)
class Reach:
    """Joint margins over a grid of platform tilts (radians throughout)."""

    tilt: np.ndarray  # (N, 2) platform roll, pitch
    joints: np.ndarray  # (N, 12) the balanced posture's joint angles
    margin: np.ndarray  # (N, 12) distance to the nearer joint limit (< 0: beyond it)
    # Where a leg cannot reach its sole at all, the joints are NaN and the margins UNREACHABLE.


def tilt_grid(amplitude: float, steps: int = 11) -> np.ndarray:
    """(N, 2) roll, pitch on a square grid over ±amplitude (its corners included)."""
    axis = np.linspace(-amplitude, amplitude, steps)
    roll, pitch = np.meshgrid(axis, axis, indexing="ij")
    return np.stack([roll.ravel(), pitch.ravel()], axis=1)


def balanced_posture_reach(
    tilt: np.ndarray,
    stance: str = "double",
    kin: RobotKinematics | None = None,
    height_from: str = "centre",
) -> Reach:
    """The balanced posture at each tilt: soles on the platform (pivot at the support centre),
    torso upright, CoM above the support centre at its nominal height, in the gravity frame.

    `stance` "double" keeps both soles on the platform; "single" stands on the left sole with
    the right foot hanging level SWING_LIFT_M above it, where single-leg stance lifts it;
    "touchdown" is a step's extreme: both soles on the platform and the CoM above the left
    sole, at the double-stance height counted from the feet's centre (as the stepping
    controllers hold it; `gss.control.adjustments`, Eq. 5). `height_from` "sole" counts that
    height from the stance sole instead, which the downhill leg cannot reach at 25°.
    """
    kin = kin or default_kinematics()
    tilt = np.atleast_2d(np.asarray(tilt, float))
    n = len(tilt)
    nom = nominal_stance(kin)
    rot = euler321_matrix(np.c_[tilt, np.zeros(n)])  # platform attitude per tilt
    if stance not in STANCES:
        raise ValueError(f"stance must be one of {', '.join(STANCES)}, got {stance!r}")
    if height_from not in ("centre", "sole"):
        raise ValueError(f"height_from must be 'centre' or 'sole', got {height_from!r}")
    centre = nom.sole_pose["L"][:3] if stance != "double" else np.zeros(3)
    height = np.full(n, float(np.linalg.norm(nom.com - centre)))
    if stance == "touchdown":
        height = np.full(n, float(nom.com[2]))
        if height_from == "centre":  # the feet's centre lies this far above the stance sole
            height += np.einsum("nij,j->ni", rot, -centre)[:, 2]
    soles = {}
    for side in ("L", "R"):
        pos = np.einsum("nij,j->ni", rot, nom.sole_pose[side][:3] - centre)
        soles[side] = (pos, rot)
    if stance == "single":  # the hanging foot: level, beside and above the stance sole
        beside = nom.sole_pose["R"][:3] - nom.sole_pose["L"][:3] + [0.0, 0.0, SWING_LIFT_M]
        soles["R"] = (soles["L"][0] + beside, np.broadcast_to(np.eye(3), (n, 3, 3)))
    com = np.c_[np.zeros((n, 2)), height]
    try:
        _, joints = torso_pose_for_com(com, np.eye(3), soles["L"], soles["R"], kin=kin)
    except IKError:  # some tilt is out of reach: solve one by one, NaN where a leg is too short
        joints = np.full((n, 12), np.nan)
        for i in range(n):
            one = {s: (pos[i : i + 1], r[i : i + 1]) for s, (pos, r) in soles.items()}
            try:
                joints[i] = torso_pose_for_com(
                    com[i : i + 1], np.eye(3), one["L"], one["R"], kin=kin
                )[1][0]
            except IKError:
                pass
    p = kin.params
    margin = np.minimum(joints - p.lower, p.upper - joints)
    return Reach(tilt, joints, np.where(np.isnan(margin), UNREACHABLE, margin))
