"""The control law θ̈ = (AB)⁻¹ A q (Eq. 14) with its conditioning check, and Eq. 15.

A is kept as an index vector of the 12 selected actions (rows of B), not as a 12×35 matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gss.control.actions import JOINT
from robot_io import lapack

COND_MAX = 1e4  # AB worse is rejected (1e4–1e10 near singularity: docs/design.md#control-law)
DAMPING = 1e-2  # damped least squares used when AB is rejected


@dataclass
class Solution:
    ddtheta: np.ndarray  # (12,) joint accelerations
    cond: float  # condition number of AB
    rejected: bool  # AB was too badly conditioned; a damped solve was used


def mutual_influence(b: np.ndarray) -> np.ndarray:
    """c_ij = |b_i·b_j| / (‖b_i‖ ‖b_j‖) (Eq. 15) for all pairs of rows of b."""
    norms = np.sqrt(np.add.reduce(b * b, axis=1))  # np.linalg.norm's sum, without its wrapper
    norms = np.where(norms > 0, norms, 1.0)
    unit = b / norms[:, None]
    return np.abs(unit @ unit.T)


def solve(
    b: np.ndarray,
    selected: np.ndarray,
    q: np.ndarray,
    offset: np.ndarray,
    prior: np.ndarray | None = None,
) -> Solution:
    """Joint accelerations realising the selected actions' targets q (Eq. 14).

    Each action is affine in θ̈: value_j = b_j·θ̈ + offset_j, so AB θ̈ = A(q − offset).
    One SVD AB = U S Vᵀ gives both the condition number and the solution: θ̈ = V S⁻¹ Uᵀ r, or
    when AB is rejected the damped least squares ABᵀ(AB ABᵀ + λ²I)⁻¹ r = V S (S² + λ²)⁻¹ Uᵀ r.
    `prior` (indices of another selection of 12 rows) makes the damped solve one about that
    selection's solution θ̈₀ instead of about zero: θ̈₀ + V S (S² + λ²)⁻¹ Uᵀ (r − AB θ̈₀), so
    the directions AB cannot act in follow θ̈₀.
    """
    ab = b[selected]
    rhs = q[selected] - offset[selected]
    u, s, vt = lapack.svd(ab)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    ur = u.T @ rhs
    if cond <= COND_MAX:
        return Solution(vt.T @ (ur / s), cond, False)
    lam2 = (DAMPING * s[0]) ** 2
    if prior is not None:
        base = solve(b, prior, q, offset).ddtheta
        ur = u.T @ (rhs - ab @ base)
        return Solution(base + vt.T @ (ur * s / (s * s + lam2)), cond, True)
    return Solution(vt.T @ (ur * s / (s * s + lam2)), cond, True)


def joints_near_limits(
    theta: np.ndarray,
    dtheta: np.ndarray,
    ddtheta: np.ndarray,
    thresholds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """Boolean mask of joints whose position, velocity or acceleration is in its ε-neighbourhood.

    thresholds: (upper − ε1, lower + ε1, vmax − ε2, amax − ε3), `JointLimits.near_thresholds`."""
    pos_hi, pos_lo, vel, acc = thresholds
    return (theta > pos_hi) | (theta < pos_lo) | (np.abs(dtheta) > vel) | (np.abs(ddtheta) > acc)


def replace_for_limits(selected: np.ndarray, b: np.ndarray, near: np.ndarray) -> np.ndarray:
    """For each joint near its limit, swap in its single-joint action (Table 5 footnote, Eq. 15).

    The selected action replaced is the one with the largest influence on that joint,
    |b_i·e_k| / ‖b_i‖ (Eq. 15 with b_k = e_k); single-joint actions already selected stay.
    """
    out = selected.copy()
    for k in np.flatnonzero(near):
        joint_action = JOINT[k]
        if joint_action in out:
            continue
        rows = b[out]
        influence = np.abs(rows[:, k]) / np.maximum(np.linalg.norm(rows, axis=1), 1e-12)
        influence[np.isin(out, JOINT)] = -1.0  # never displace another limit action
        out[int(np.argmax(influence))] = joint_action
    return out
