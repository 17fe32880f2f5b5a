"""Contact geometry shared by the plant (ground truth) and the estimator: ZMP, support zone, flip.

Pure functions on arrays, so the same formulas serve simulator truth and sensor-based estimates.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation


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


def support_polygon(corners_plane_xy: np.ndarray) -> np.ndarray:
    """Support zone: convex hull (counter-clockwise vertices, m×2) of the stance sole corners."""
    hull = ConvexHull(corners_plane_xy)
    return corners_plane_xy[hull.vertices]


def polygon_margin(polygon: np.ndarray, point_xy: np.ndarray) -> float:
    """Signed distance of a point to a convex CCW polygon's boundary: > 0 inside, < 0 outside."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward for CCW
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    dist_out = ((point_xy - polygon) * normals).sum(axis=1)
    return float(-dist_out.max())


def flip_angles(corners_now: np.ndarray, corners_nominal: np.ndarray) -> np.ndarray:
    """Flip angles (θ_S1 roll, θ_S2 pitch) of the stance soles, taken as one rigid body.

    Both point sets are in the platform frame; a Kabsch fit of the nominal contact corners onto
    the current ones gives the rotation, whose 3-2-1 Euler roll and pitch are the flip angles.
    Works for one or several stance feet alike.
    """
    a = corners_now - corners_now.mean(axis=0)
    b = corners_nominal - corners_nominal.mean(axis=0)
    rot, _ = Rotation.align_vectors(a, b)
    yaw_pitch_roll = rot.as_euler("ZYX")
    return np.array([yaw_pitch_roll[2], yaw_pitch_roll[1]])


def euler321_matrix(angles: np.ndarray) -> np.ndarray:
    """Rotation matrix R = Rz(θ3) Ry(θ2) Rx(θ1) of 3-2-1 Euler angles [θ1, θ2, θ3]."""
    a = np.asarray(angles)
    return Rotation.from_euler("ZYX", a[..., ::-1]).as_matrix()
