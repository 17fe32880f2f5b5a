"""The reward of Eq. 19: how closely the joints track the motion, and a penalty for falling."""

from __future__ import annotations

import numpy as np

FAILURE_REWARD = -100.0  # Eq. 19's reward of a failed tick


def reward(
    theta_d: np.ndarray, theta: np.ndarray, span: np.ndarray, failed: np.ndarray | bool
) -> np.ndarray:
    """Eq. 19: the mean normalised joint-tracking closeness 1 − |θ^d − θ| / span over the 12
    joints of each tick (the last axis), FAILURE_REWARD on a failed tick; one tick gives a
    0-d array, a recording's (n, 12) arrays give (n,)."""
    r = np.mean(1.0 - np.abs(theta_d - theta) / span, axis=-1)
    return np.where(np.asarray(failed, bool), FAILURE_REWARD, r)
