"""The standing postures reach the Section 5.1 tilt range with the Table 6 ε to spare."""

import numpy as np
import pytest

from gss.control.gains import gains
from gss.motions.reachability import balanced_posture_reach, tilt_grid
from robot_io.frames import euler321_matrix
from robot_io.robot_model import JOINT_NAMES

SIM_TILT = np.deg2rad(25.0)


@pytest.mark.parametrize("stance", ["double", "single"])
def test_balanced_posture_keeps_eps_margin_over_25_deg_of_tilt(stance, kin):
    grid = tilt_grid(SIM_TILT, 11)
    disc = grid[np.hypot(grid[:, 0], grid[:, 1]) <= SIM_TILT + 1e-9]
    reach = balanced_posture_reach(disc, stance, kin)
    eps = max(gains(level).eps_joint[0] for level in (1, 2, 3))  # 10°
    worst = reach.margin.min(axis=0)
    short = {JOINT_NAMES[i]: round(float(np.degrees(m)), 1) for i, m in enumerate(worst) if m < eps}
    assert not short, f"joints within ε of a limit somewhere in ±25°: {short}"


def test_balanced_posture_is_what_it_claims(kin):
    """At a tilt the solved posture has the soles on the platform, the CoM above the centre."""
    tilt = np.deg2rad([[20.0, -15.0]])
    reach = balanced_posture_reach(tilt, "double", kin)
    joints = reach.joints[0]
    # Rebuild with the torso upright at the origin height the IK chose: CoM over the sole midpoint.
    q = kin.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), joints)
    soles = kin.sole_poses(q)
    mid = 0.5 * (soles["L"].translation + soles["R"].translation)
    com = kin.com(q) - mid
    assert abs(com[0]) < 1e-6 and abs(com[1]) < 1e-6
    rot = euler321_matrix(np.r_[tilt[0], 0.0])
    for side in ("L", "R"):
        assert np.allclose(soles[side].rotation, rot, atol=1e-8)


def test_first_layer_joint_ranges_fail_the_check(kin):
    """The check can fail: the first layer's ankle roll limit (±35°) is short on one leg."""
    grid = tilt_grid(SIM_TILT, 5)
    reach = balanced_posture_reach(grid, "single", kin)
    roll = JOINT_NAMES.index("L_ankle_roll")
    used = np.abs(reach.joints[:, roll]).max()
    assert used > np.deg2rad(35.0 - 10.0)


def _disc(steps: int = 11) -> np.ndarray:
    grid = tilt_grid(SIM_TILT, steps)
    return grid[np.hypot(grid[:, 0], grid[:, 1]) <= SIM_TILT + 1e-9]


def test_a_step_reaches_the_platform_when_the_com_height_counts_from_the_feet(kin):
    """The touchdown posture (CoM over one sole, both soles down) within ±25° of tilt, ε spare;
    with the height counted from the stance sole the downhill leg is too short there."""
    eps = max(gains(level).eps_joint[0] for level in (1, 2, 3))
    reach = balanced_posture_reach(_disc(), "touchdown", kin)
    assert reach.margin.min() >= eps
    from_sole = balanced_posture_reach(_disc(), "touchdown", kin, height_from="sole")
    out = np.isnan(from_sole.joints).any(axis=1)
    assert out.any() and np.all(from_sole.margin[out] < 0)
    # where it is out of reach the swing (right) leg is downhill: positive roll
    assert np.all(from_sole.tilt[out, 0] > 0)


def test_an_unknown_stance_is_refused(kin):
    with pytest.raises(ValueError, match="touchdown"):
        balanced_posture_reach(_disc(3), "kneeling", kin)


def test_an_unknown_height_origin_is_refused(kin):
    with pytest.raises(ValueError, match="height_from"):
        balanced_posture_reach(_disc(3), "touchdown", kin, height_from="hip")
