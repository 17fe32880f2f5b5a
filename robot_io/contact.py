"""Contact geometry shared by the plant (ground truth) and the estimator: ZMP, support zone, flip.

Pure functions on arrays, so the same formulas serve simulator truth and sensor-based estimates.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from robot_io import lapack
from robot_io.frames import roll_pitch_from_matrix


def zmp_from_wrenches(
    origins: np.ndarray,
    rotations: np.ndarray,
    wrenches: np.ndarray,
    plane_point: np.ndarray,
    plane_normal: np.ndarray,
) -> tuple[np.ndarray, float]:
    """ZMP on a plane from contact wrenches measured in sensor frames.

    origins (k,3) sensor frame origins in the world, rotations (k,3,3) sensor-to-world, wrenches
    (k,6) force then torque acting on the robot, expressed in the sensor frames at their origins.
    Returns (zmp (3,), normal force): zmp = o + (n × τ_o) / (n · f) with o the plane point.
    The normal force is returned so callers can tell "no contact" (≈ 0) from a real ZMP.
    """
    f_w = np.einsum("kij,kj->ki", rotations, wrenches[:, :3])
    t_w = np.einsum("kij,kj->ki", rotations, wrenches[:, 3:])
    f = f_w.sum(axis=0)
    tau_o = (t_w + np.cross(origins - plane_point, f_w)).sum(axis=0)
    fn = float(plane_normal @ f)
    if abs(fn) < 1e-9:
        return np.full(3, np.nan), fn
    return plane_point + np.cross(plane_normal, tau_o) / fn, fn


def zmp_from_points(points: np.ndarray, normal_forces: np.ndarray) -> np.ndarray:
    """ZMP of point contacts on one plane: the normal-force-weighted mean of the points."""
    total = normal_forces.sum()
    if total <= 0:
        return np.full(3, np.nan)
    return (normal_forces[:, None] * points).sum(axis=0) / total


class SupportZone:
    """The support zone: convex hull of the stance sole corners on the platform plane.

    Built once per change of stance (the hull and its edge normals are cached), so the per-tick
    question "how far inside is the ZMP" is one small matrix product.
    """

    def __init__(self, corners_plane_xy: np.ndarray) -> None:
        hull = ConvexHull(corners_plane_xy)
        self.vertices = corners_plane_xy[hull.vertices]  # counter-clockwise
        edges = np.roll(self.vertices, -1, axis=0) - self.vertices
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward for CCW
        self._normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        self._offsets = (self._normals * self.vertices).sum(axis=1)
        self.centre = self.vertices.mean(axis=0)
        rel = self.vertices - self.centre
        # [x min, x max, y min, y max] of the zone about its centre
        self.extent = np.array([rel[:, 0].min(), rel[:, 0].max(), rel[:, 1].min(), rel[:, 1].max()])

    def margin(self, point_xy: np.ndarray) -> float:
        """Signed distance to the boundary: > 0 inside, < 0 outside (exact inside)."""
        return float((self._offsets - self._normals @ point_xy).min())


def kabsch_rotation(current: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """Rotation R minimising ‖(current − c̄) − R (nominal − n̄)‖ (proper, det = +1).

    Same answer as scipy's Rotation.align_vectors on centred points (tested), at a fraction of
    its per-call cost, which matters on the per-tick path.
    """
    # (np.mean's own sum and division, without its wrapper: this runs on every plant tick)
    a = current - np.add.reduce(current, axis=0) / len(current)
    b = nominal - np.add.reduce(nominal, axis=0) / len(nominal)
    u, _, vt = lapack.svd(a.T @ b)  # np.linalg.svd's numbers, without its wrapper
    d = 1.0 if _det3(u @ vt) > 0.0 else -1.0  # the product is orthogonal: det is ±1
    return (u * np.array([1.0, 1.0, d])) @ vt


def _det3(m: np.ndarray) -> float:
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def flip_angles(corners_now: np.ndarray, corners_nominal: np.ndarray) -> np.ndarray:
    """Flip angles (θ_S1 roll, θ_S2 pitch) of the stance soles, taken as one rigid body.

    Both point sets are in the platform frame; a Kabsch fit of the nominal contact corners onto
    the current ones gives the rotation R = Rz Ry Rx, whose 3-2-1 roll and pitch are the flip
    angles. Works for one or several stance feet alike.
    """
    return roll_pitch_from_matrix(kabsch_rotation(corners_now, corners_nominal))
