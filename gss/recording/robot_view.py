"""The 3D scene of a recording: robot links, platform box, ZMP, CoM and the support polygon.

Link poses come from the pinocchio model of the one URDF (`RobotKinematics`), composed with
quaternions over all ticks at once (one array operation per joint, no per-tick loop), and go
to the viewer as `Transform3D`s from the world frame to each link's frame, which the URDF's
geometry is attached to. The support polygon is the convex hull of the loaded soles' corners in
the platform frame; it is recomputed only when the set of loaded soles changes.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from types import ModuleType

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull, QhullError

from gss.recording import layout as L
from robot_io.frames import (
    axis_quat,
    euler321_matrix,
    euler321_quaternion_composed,
    qconj,
    qmul,
    qrot,
)
from robot_io.kinematics import RobotKinematics
from robot_io.robot_model import JOINT_NAMES, SOLE_LINKS

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
}
CONTACT_SHARE = 0.05  # a sole carrying more than this share of the weight is in support
PLATFORM_SIZE = (1.6, 1.6, 0.05)  # m, as the plant builds it (PlantConfig.platform_size)


def _quat_of(rotation: np.ndarray) -> np.ndarray:
    return pin.Quaternion(np.asarray(rotation)).coeffs().copy()  # (x, y, z, w)


class RobotView:
    """World poses of every URDF link from the base pose and the 12 joint angles."""

    def __init__(self, kin: RobotKinematics | None = None) -> None:
        self.kin = kin or RobotKinematics.default()
        m = self.kin.model
        names = list(JOINT_NAMES)
        self._chain = []
        for j in range(2, m.njoints):  # 0 universe, 1 the free-flyer base
            kind = m.joints[j].shortname()
            if kind not in _AXES:
                raise ValueError(f"joint {m.names[j]}: {kind} is not a revolute x/y/z joint")
            place = m.jointPlacements[j]
            self._chain.append(
                (
                    j,
                    m.parents[j],
                    place.translation.copy(),
                    _quat_of(place.rotation),
                    np.array(_AXES[kind]),
                    names.index(m.names[j]),
                )
            )
        self._links = {
            f.name: (f.parentJoint, f.placement.translation.copy(), _quat_of(f.placement.rotation))
            for f in m.frames
            if f.type == pin.FrameType.BODY
        }
        self.sole_corners = self.kin.params.sole_corners_local()  # (4, 3), sole frame
        self.contact_force = CONTACT_SHARE * self.kin.params.weight

    @property
    def links(self) -> list[str]:
        return list(self._links)

    def link_poses(
        self,
        base_pos: np.ndarray,
        base_quat: np.ndarray,
        joints: np.ndarray,
        links: tuple[str, ...] | None = None,
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{link: (position (n, 3), quaternion xyzw (n, 4))} in the frame of the base pose."""
        joints = np.asarray(joints, float)
        poses = {1: (np.asarray(base_pos, float), np.asarray(base_quat, float))}
        for j, parent, t, q_place, axis, i in self._chain:
            p_par, q_par = poses[parent]
            poses[j] = (
                p_par + qrot(q_par, t),
                qmul(qmul(q_par, q_place), axis_quat(axis, joints[:, i])),
            )
        out = {}
        for name in links or tuple(self._links):
            j, t, q_frame = self._links[name]
            p, q = poses[j]
            out[name] = (p + qrot(q, t), qmul(q, q_frame))
        return out

    def base_on_platform(
        self, joints: np.ndarray, platform_pose: np.ndarray, flip: np.ndarray, loads: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """A base pose for signals that carry none (run_episode): the more loaded sole sits at
        its starting place on the platform (the plant starts with the soles' midpoint on the
        pivot), tilted by the flip angles; the rest follows the joint angles."""
        n = len(joints)
        rel = self.link_poses(
            np.zeros((n, 3)), np.tile(IDENTITY, (n, 1)), joints, tuple(SOLE_LINKS.values())
        )
        mid0 = 0.5 * sum(rel[s][0][0] for s in SOLE_LINKS.values())
        q_plat = euler321_quaternion_composed(platform_pose[:, 3:6])
        q_tilt = qmul(q_plat, euler321_quaternion_composed(np.column_stack([flip, np.zeros(n)])))
        cands = []
        for sole in SOLE_LINKS.values():
            p_rel, q_rel = rel[sole]
            q_sole = qmul(q_tilt, q_rel[0])
            p_sole = platform_pose[:, :3] + qrot(q_plat, p_rel[0] - mid0)
            q_base = qmul(q_sole, qconj(q_rel))
            cands.append((p_sole - qrot(q_base, p_rel), q_base))
        left = (np.asarray(loads)[:, 0] >= np.asarray(loads)[:, 1])[:, None]
        return (np.where(left, cands[0][0], cands[1][0]), np.where(left, cands[0][1], cands[1][1]))

    def sole_corners_platform(self, poses: dict, platform_pose: np.ndarray) -> np.ndarray:
        """(n, 2, 4, 3) corners of the L and R soles in the platform frame."""
        rot = euler321_matrix(platform_pose[:, 3:6])
        out = []
        for sole in SOLE_LINKS.values():
            p, q = poses[sole]
            world = p[:, None] + qrot(q[:, None], self.sole_corners[None])
            out.append(np.einsum("nji,nkj->nki", rot, world - platform_pose[:, None, :3]))
        return np.stack(out, axis=1)


_SHARED: list[RobotView] = []


def shared_view() -> RobotView:
    """One RobotView per process: building the pinocchio model costs more than a block."""
    if not _SHARED:
        _SHARED.append(RobotView())
    return _SHARED[0]


def support_polygon(corners: np.ndarray) -> np.ndarray:
    """Closed ring (m+1, 2) of the convex hull of sole corners (k, 3) on the platform plane."""
    xy = corners[:, :2]
    try:
        ring = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):
        return np.zeros((0, 2))
    return np.vstack([ring, ring[:1]])


Send = Callable[[str, np.ndarray, np.ndarray, object], None]


class Scene:
    """Derived viewer entities from blocks of messages; remembers the support state across
    blocks. ``send(entity, ticks, sim_time, columns)`` logs one column block."""

    def __init__(
        self,
        send: Send,
        log: Callable[..., None],
        send_chunks: Callable[[list], None],
        view: RobotView | None = None,
    ) -> None:
        self.send = send
        self.log = log
        self.send_chunks = send_chunks
        self.view = view or shared_view()
        params = self.view.kin.params
        self.lower, self.span = params.lower, params.upper - params.lower
        self._contact = -1  # loaded soles as bits (1 left, 2 right); -1 before the first tick
        self.shown = tuple(SOLE_LINKS.values())  # links with geometry (set by `static`)

    @cached_property
    def rr(self) -> ModuleType:
        """The rerun module, imported on first use."""
        import rerun as rr

        return rr

    def static(self) -> None:
        """The robot's URDF geometry (frames named by link), the platform box, series names."""
        from gss.control.actions import ACTION_NAMES
        from robot_io.robot_model import urdf_path

        rr = self.rr
        tree = rr.urdf.UrdfTree.from_file_path(urdf_path(), L.WORLD)
        shown = [n for n in self.view.links if tree.get_visual_geometry_paths(n)]
        self.shown = tuple(dict.fromkeys([*shown, *SOLE_LINKS.values()]))
        stream = tree.stream(include_joint_transforms=False)
        self.send_chunks(
            stream.drop(content=f"/{L.WORLD}/{tree.name}/collision_geometries/**").to_chunks()
        )
        sx, sy, sz = PLATFORM_SIZE
        self.log(
            L.PLATFORM_BOX,
            rr.Boxes3D(
                half_sizes=[[sx / 2, sy / 2, sz / 2]],
                centers=[[0, 0, -sz / 2]],
                colors=[[140, 128, 115, 90]],
                fill_mode="solid",
            ),
        )
        series = {
            L.PLATFORM_ANGLES: ["roll", "pitch", "yaw"],
            L.JOINT_RANGE: list(JOINT_NAMES),
        }
        for entity, names in series.items():
            self.log(entity, rr.SeriesLines(names=names))
        # A raster: a dot at the action's index on each tick it is selected.
        self.log(
            L.ACTIVE_ACTIONS,
            rr.SeriesPoints(names=list(ACTION_NAMES), marker_sizes=[2.0] * len(ACTION_NAMES)),
        )

    # -- per block ----------------------------------------------------------------------------
    def platform(self, ticks: np.ndarray, times: np.ndarray, pose: np.ndarray) -> None:
        rr = self.rr
        self.send(
            L.PLATFORM,
            ticks,
            times,
            rr.Transform3D.columns(
                translation=pose[:, :3], quaternion=euler321_quaternion_composed(pose[:, 3:6])
            ),
        )
        self.send(L.PLATFORM_ANGLES, ticks, times, rr.Scalars.columns(scalars=pose[:, 3:6]))

    def joints(self, ticks: np.ndarray, times: np.ndarray, joint_pos: np.ndarray) -> None:
        rng = (joint_pos - self.lower) / self.span
        self.send(L.JOINT_RANGE, ticks, times, self.rr.Scalars.columns(scalars=rng))

    def actions(self, ticks: np.ndarray, times: np.ndarray, active: np.ndarray) -> None:
        idx = np.where(np.asarray(active) > 0, np.arange(active.shape[1], dtype=float), np.nan)
        self.send(L.ACTIVE_ACTIONS, ticks, times, self.rr.Scalars.columns(scalars=idx))

    def robot(
        self,
        ticks: np.ndarray,
        times: np.ndarray,
        *,
        base_pos: np.ndarray,
        base_quat: np.ndarray,
        joints: np.ndarray,
        platform_pose: np.ndarray,
        zmp: np.ndarray,
        com: np.ndarray,
        loads: np.ndarray,
    ) -> None:
        """Links, CoM, and in the platform frame the ZMP and the support polygon."""
        rr, n = self.rr, len(ticks)
        if n == 0:
            return
        poses = self.view.link_poses(base_pos, base_quat, joints, self.shown)
        for link, (p, q) in poses.items():
            self.send(
                f"{L.LINKS}/{link}",
                ticks,
                times,
                rr.Transform3D.columns(
                    translation=p,
                    quaternion=q,
                    parent_frame=[L.WORLD_FRAME] * n,
                    child_frame=[link] * n,
                ),
            )
        self.send(L.COM, ticks, times, rr.Points3D.columns(positions=com))
        rot = euler321_matrix(platform_pose[:, 3:6])
        zmp_p = np.einsum("nji,nj->ni", rot, zmp - platform_pose[:, :3])
        com_p = np.einsum("nji,nj->ni", rot, com - platform_pose[:, :3])
        ok = np.isfinite(zmp_p).all(axis=1)
        lengths = ok.astype(np.int64)
        self.send(L.ZMP, ticks, times, rr.Points3D.columns(positions=zmp_p[ok]).partition(lengths))
        self.send(
            f"{L.SUPPORT_2D}/zmp",
            ticks,
            times,
            rr.Points2D.columns(positions=_top(zmp_p[ok])).partition(lengths),
        )
        self.send(f"{L.SUPPORT_2D}/com", ticks, times, rr.Points2D.columns(positions=_top(com_p)))
        self._support(ticks, times, poses, platform_pose, loads)

    def _support(self, ticks, times, poses, platform_pose, loads) -> None:  # noqa: ANN001
        code = (np.asarray(loads) > self.view.contact_force) @ np.array([1, 2])
        change = np.flatnonzero(code != np.concatenate([[self._contact], code[:-1]]))
        self._contact = int(code[-1])
        if change.size == 0:
            return
        corners = self.view.sole_corners_platform(
            {s: (p[change], q[change]) for s, (p, q) in poses.items() if s in SOLE_LINKS.values()},
            platform_pose[change],
        )
        rings = []
        for i, c in enumerate(code[change]):  # one hull per change of support, not per tick
            soles = [k for k in (0, 1) if c & (1 << k)]
            rings.append(
                support_polygon(corners[i, soles].reshape(-1, 3)) if soles else np.zeros((0, 2))
            )
        counts = np.array([1 if len(r) else 0 for r in rings])
        strips = [r for r in rings if len(r)]
        rr = self.rr
        self.send(
            L.SUPPORT,
            ticks[change],
            times[change],
            rr.LineStrips3D.columns(
                strips=[np.column_stack([r, np.full(len(r), 1e-3)]) for r in strips]
            ).partition(counts),
        )
        self.send(
            f"{L.SUPPORT_2D}/zone",
            ticks[change],
            times[change],
            rr.LineStrips2D.columns(strips=[_top(r) for r in strips]).partition(counts),
        )


def _top(xy: np.ndarray) -> np.ndarray:
    """Platform-plane (x, y) to the 2D top view: forward up the screen, left to the left."""
    xy = np.asarray(xy, float)
    return np.column_stack([-xy[:, 1], -xy[:, 0]]) if len(xy) else np.zeros((0, 2))
