"""Linear-inverted-pendulum pattern generator: ZMP preview control (Kajita et al., ICRA 2003).

Cart-table model per horizontal axis: state x = [c, ċ, c̈], input the CoM jerk u, ZMP output
p = c − (z_c/g) c̈. The servo form with integral action and preview,

    u_k = −G_i Σ_{i≤k} (p_i − p_i^ref) − G_x x_k − Σ_{j=1..N} G_p(j) p^ref_{k+j},

comes from the discrete LQ problem min Σ Q_e e² + R Δu² on the augmented system (Katayama
et al. 1985), solved with scipy.linalg.solve_discrete_are. The preview sum of every tick is one
sliding-window product; only the 3-state recursion runs in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.linalg import solve_discrete_are

from gss.catalog import CONTROL_DT

PREVIEW_TIME = 1.6  # s (Kajita 2003): the gains beyond it carry < 0.1 % of the total weight


@dataclass(frozen=True)
class PreviewGains:
    """Cart-table matrices and preview-control gains for one (dt, z_c) pair."""

    dt: float
    z_c: float
    gravity: float
    a: np.ndarray  # (3, 3)
    b: np.ndarray  # (3,)
    c: np.ndarray  # (3,)
    g_i: float
    g_x: np.ndarray  # (3,)
    g_p: np.ndarray  # (N,) weights of p_ref(k+1) … p_ref(k+N)

    @property
    def horizon(self) -> int:
        return len(self.g_p)


@cache
def preview_gains(
    z_c: float,
    dt: float = CONTROL_DT,
    gravity: float = 9.81,
    preview_time: float = PREVIEW_TIME,
    q_e: float = 1.0,
    r: float = 1e-6,
) -> PreviewGains:
    """Gains of the preview controller for CoM height z_c (cached: one DARE per robot)."""
    a = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    b = np.array([dt**3 / 6, dt * dt / 2, dt])
    c = np.array([1.0, 0.0, -z_c / gravity])
    # Augmented system on [e_k, Δx_k]: e_{k+1} = e_k + c A Δx_k + c b Δu_k − Δp^ref_{k+1}.
    a_t = np.zeros((4, 4))
    a_t[0, 0] = 1.0
    a_t[0, 1:] = c @ a
    a_t[1:, 1:] = a
    b_t = np.concatenate(([c @ b], b))[:, None]
    q_t = np.zeros((4, 4))
    q_t[0, 0] = q_e
    p = solve_discrete_are(a_t, b_t, q_t, np.array([[r]]))
    s = 1.0 / (r + float((b_t.T @ p @ b_t)[0, 0]))
    k = s * (b_t.T @ p @ a_t)[0]  # [G_i, G_x]
    a_cl = a_t - b_t @ k[None, :]
    n = round(preview_time / dt)
    g_p = np.empty(n)
    x_j = -a_cl.T @ p @ np.array([1.0, 0, 0, 0])  # X_1
    g_p[0] = -k[0]
    for j in range(1, n):
        g_p[j] = s * float(b_t[:, 0] @ x_j)
        x_j = a_cl.T @ x_j
    return PreviewGains(dt, z_c, gravity, a, b, c, float(k[0]), k[1:].copy(), g_p)


@dataclass(frozen=True)
class CoMTrajectory:
    """Horizontal CoM position, velocity, acceleration (N, 2) and its cart-table ZMP."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    zmp: np.ndarray  # c − (z_c/g) c̈, what the robot's ZMP would be if it were the model


def preview_control(
    zmp_ref: np.ndarray, gains: PreviewGains, x0: np.ndarray | None = None
) -> CoMTrajectory:
    """CoM trajectory whose ZMP follows zmp_ref (N, 2) sampled every gains.dt.

    The reference is held at its last value beyond its end (the preview looks ahead). x0: the
    initial [c, ċ, c̈] per axis (3, 2); default at rest over the first ZMP reference point.
    """
    ref = np.asarray(zmp_ref, float)
    if ref.ndim == 1:
        ref = ref[:, None]
    n, m = ref.shape
    padded = np.concatenate([ref, np.repeat(ref[-1:], gains.horizon, axis=0)])
    # preview[k] = Σ_j G_p(j) p_ref(k + j), j = 1..N, for every k at once.
    windows = sliding_window_view(padded[1:], gains.horizon, axis=0)[:n]  # (n, m, N)
    preview = windows @ gains.g_p
    x = np.zeros((3, m))
    x[0] = ref[0]
    if x0 is not None:
        x = np.array(x0, float).reshape(3, m)
    a, b, c, g_x, g_i = gains.a, gains.b, gains.c, gains.g_x, gains.g_i
    states = np.empty((n, 3, m))
    err_sum = np.zeros(m)
    for k in range(n):
        states[k] = x
        err_sum += c @ x - ref[k]
        u = -g_i * err_sum - g_x @ x - preview[k]
        x = a @ x + np.outer(b, u)
    return CoMTrajectory(
        states[:, 0], states[:, 1], states[:, 2], np.einsum("j,njm->nm", c, states)
    )
