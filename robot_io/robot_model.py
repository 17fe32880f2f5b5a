"""GoRoBoT-II parameters (from the one TOML file) and the one URDF generated from them.

pybullet and pinocchio both load the URDF written here, so the two can never describe different
robots. Joint and link names are the contract between them: map by name, never by index.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

LEGS = ("L", "R")
JOINT_KINDS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
# Joints whose sign flips between the legs for the same anatomical motion: their limits mirror.
MIRRORED_KINDS = frozenset({"hip_yaw", "hip_roll", "ankle_roll"})
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEGS for kind in JOINT_KINDS)
N_JOINTS = len(JOINT_NAMES)
BASE_LINK = "torso"
SOLE_LINKS = {"L": "L_sole", "R": "R_sole"}
SOLE_JOINTS = {"L": "L_sole_joint", "R": "R_sole_joint"}
SIDE_SIGN = {"L": 1.0, "R": -1.0}
# s, the control period: the servos and the platform run at 200 Hz, and every node, plant and
# controller ticks at this period (the serial protocol carries it in microseconds).
CONTROL_DT = 0.005


@dataclass(frozen=True)
class SensorSpec:
    """The robot's sensors: the `[sensors]` table of the parameter file, checked once.

    No defaults here: the parameter file is the one place the values live (the plant's sensor
    model and the estimator both read them from this).
    """

    encoder_resolution: float  # rad per count (> 0)
    encoder_noise: float  # rad rms, on top of quantisation
    gyro_noise: float  # rad/s rms per sample
    gyro_bias_sigma: float  # rad/s: spread of the per-episode constant bias
    accel_noise: float  # m/s² rms
    accel_bias_sigma: float  # m/s²
    ft_force_noise: float  # N rms
    ft_torque_noise: float  # N·m rms

    @classmethod
    def from_table(cls, table: Mapping) -> SensorSpec:
        """Parse the `[sensors]` table; unknown or missing keys and bad values raise ValueError."""
        where = "robot parameter file [sensors]"
        if not isinstance(table, Mapping):
            raise ValueError(f"{where}: must be a table, got {table!r}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(table) - set(names))
        if unknown:
            listed = ", ".join(map(repr, unknown))
            raise ValueError(f"{where}: unknown key {listed}; valid: {', '.join(names)}")
        values = {}
        for name in names:
            if name not in table:
                raise ValueError(f"{where}: missing the key {name!r}")
            v = table[name]
            number = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            positive = name == "encoder_resolution"
            if not number or v < 0 or (positive and v == 0):
                need = "positive" if positive else "non-negative"
                raise ValueError(f"{where}: {name} must be a {need} number, got {v!r}")
            values[name] = float(v)
        return cls(**values)


@dataclass(frozen=True)
class RobotParams:
    """Everything the simulation and the controllers need to know about the robot."""

    raw: dict
    gravity: float
    joint_names: tuple[str, ...]
    lower: np.ndarray  # (12,) rad
    upper: np.ndarray  # (12,) rad
    max_velocity: np.ndarray  # (12,) rad/s
    max_acceleration: np.ndarray  # (12,) rad/s²
    max_torque: np.ndarray  # (12,) N·m
    position_gain: float
    velocity_gain: float
    sole_length: float
    sole_width: float
    sole_offset_x: float  # sole centre ahead of the ankle axis
    leg_length: float  # hip centre to sole, straight leg
    hip_width: float
    posture_knee: float
    sensors: SensorSpec

    @property
    def total_mass(self) -> float:
        leg = self.raw["leg"]
        per_leg = sum(
            leg[k]
            for k in (
                "hip_yaw_link_mass",
                "hip_roll_link_mass",
                "thigh_mass",
                "calf_mass",
                "ankle_pitch_link_mass",
                "foot_mass",
                "sole_mass",
            )
        )
        return self.raw["torso"]["mass"] + 2 * per_leg

    @property
    def weight(self) -> float:
        return self.total_mass * self.gravity

    def sole_corners_local(self) -> np.ndarray:
        """The four sole corners (4×3) in the sole frame (origin at the sole centre)."""
        hx, hy = self.sole_length / 2, self.sole_width / 2
        return np.array([[hx, hy, 0.0], [hx, -hy, 0.0], [-hx, -hy, 0.0], [-hx, hy, 0.0]])


def _default_param_path() -> Path:
    return Path(str(resources.files("robot_io") / "gorobot2.toml"))


def load_params(path: str | Path | None = None) -> RobotParams:
    """Read the robot parameter file; the packaged GoRoBoT-II file by default."""
    path = Path(path) if path is not None else _default_param_path()
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"robot parameter file {path}: {exc}") from exc
    return _params_from_dict(raw)


def _params_from_dict(raw: dict) -> RobotParams:
    try:
        jd, leg, foot = raw["joint_dynamics"], raw["leg"], raw["foot"]
        lower, upper = [], []
        for name in JOINT_NAMES:
            side, kind = name.split("_", 1)
            lo = np.radians(raw["joints"][kind]["lower_deg"])
            hi = np.radians(raw["joints"][kind]["upper_deg"])
            if side == "R" and kind in MIRRORED_KINDS:
                lo, hi = -hi, -lo
            if not lo < hi:
                raise ValueError(f"joint {name}: lower limit must be below upper limit")
            lower.append(lo)
            upper.append(hi)
        ones = np.ones(N_JOINTS)
        return RobotParams(
            raw=raw,
            gravity=float(raw["gravity"]),
            joint_names=JOINT_NAMES,
            lower=np.array(lower),
            upper=np.array(upper),
            max_velocity=ones * jd["max_velocity"],
            max_acceleration=ones * jd["max_acceleration"],
            max_torque=ones * jd["max_torque"],
            position_gain=float(raw["servo"]["position_gain"]),
            velocity_gain=float(raw["servo"]["velocity_gain"]),
            sole_length=foot["forefoot"] + foot["hindfoot"],
            sole_width=foot["width"],
            sole_offset_x=(foot["forefoot"] - foot["hindfoot"]) / 2,
            leg_length=leg["thigh_length"] + leg["calf_length"] + leg["ankle_height"],
            hip_width=leg["hip_width"],
            posture_knee=float(raw["posture"]["knee"]),
            sensors=SensorSpec.from_table(raw["sensors"]),
        )
    except KeyError as exc:
        raise ValueError(f"robot parameter file is missing the key {exc}") from exc


# --------------------------------------------------------------------------------------- URDF


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _box_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z = size
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def _link(
    name: str,
    mass: float,
    com: tuple[float, float, float],
    inertia: tuple[float, float, float],
    box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
    rgba: str = "0.7 0.7 0.75 1",
) -> str:
    geom = ""
    if box is not None:
        centre, size = box
        shape = f'<origin xyz="{_fmt(centre)}"/><geometry><box size="{_fmt(size)}"/></geometry>'
        geom = (
            f'<visual>{shape}<material name="{name}_mat"><color rgba="{rgba}"/></material>'
            f"</visual><collision>{shape}</collision>"
        )
    ixx, iyy, izz = inertia
    return (
        f'<link name="{name}"><inertial><origin xyz="{_fmt(com)}"/><mass value="{mass:.9g}"/>'
        f'<inertia ixx="{ixx:.9g}" iyy="{iyy:.9g}" izz="{izz:.9g}" ixy="0" ixz="0" iyz="0"/>'
        f"</inertial>{geom}</link>"
    )


def _joint(name: str, parent: str, child: str, origin, axis=None, limits=None) -> str:
    if axis is None:
        return (
            f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_fmt(origin)}"/></joint>'
        )
    lo, hi, effort, vel = limits
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{_fmt(origin)}"/><axis xyz="{_fmt(axis)}"/>'
        f'<limit lower="{lo:.9g}" upper="{hi:.9g}" effort="{effort:.9g}" velocity="{vel:.9g}"/>'
        f"</joint>"
    )


def generate_urdf(params: RobotParams | None = None) -> str:
    """The robot as URDF text: torso (free base) and two 6-joint legs ending in sole frames."""
    p = params or load_params()
    raw, t, leg, foot = p.raw, p.raw["torso"], p.raw["leg"], p.raw["foot"]
    small = (leg["small_link_inertia"],) * 3
    seg = leg["segment_box"]
    tsize = (t["depth"], t["width"], t["length"])
    parts = [
        f'<?xml version="1.0"?><robot name="{raw["name"]}">',
        _link(
            BASE_LINK,
            t["mass"],
            (0, 0, t["length"] / 2),
            _box_inertia(t["mass"], tsize),
            ((0, 0, t["length"] / 2), tsize),
            "0.3 0.45 0.8 1",
        ),
    ]
    sole_t = foot["sole_thickness"]
    ankle_h = leg["ankle_height"]
    foot_size = (p.sole_length, p.sole_width, ankle_h - sole_t)
    for side in LEGS:
        s = SIDE_SIGN[side]
        thigh_len, calf_len = leg["thigh_length"], leg["calf_length"]
        thigh_box = (seg, seg, thigh_len - 0.04)
        calf_box = (seg * 0.9, seg * 0.9, calf_len - 0.04)
        # Each entry: (joint kind, parent, child, joint origin in parent, child link xml).
        chain = [
            (
                "hip_yaw",
                BASE_LINK,
                f"{side}_hip_yaw_link",
                (0, s * p.hip_width / 2, 0),
                _link(f"{side}_hip_yaw_link", leg["hip_yaw_link_mass"], (0, 0, 0), small),
            ),
            (
                "hip_roll",
                f"{side}_hip_yaw_link",
                f"{side}_hip_roll_link",
                (0, 0, 0),
                _link(f"{side}_hip_roll_link", leg["hip_roll_link_mass"], (0, 0, 0), small),
            ),
            (
                "hip_pitch",
                f"{side}_hip_roll_link",
                f"{side}_thigh",
                (0, 0, 0),
                _link(
                    f"{side}_thigh",
                    leg["thigh_mass"],
                    (0, 0, -thigh_len / 2),
                    _box_inertia(leg["thigh_mass"], thigh_box),
                    ((0, 0, -thigh_len / 2), thigh_box),
                ),
            ),
            (
                "knee",
                f"{side}_thigh",
                f"{side}_calf",
                (0, 0, -thigh_len),
                _link(
                    f"{side}_calf",
                    leg["calf_mass"],
                    (0, 0, -calf_len / 2),
                    _box_inertia(leg["calf_mass"], calf_box),
                    ((0, 0, -calf_len / 2), calf_box),
                ),
            ),
            (
                "ankle_pitch",
                f"{side}_calf",
                f"{side}_ankle_pitch_link",
                (0, 0, -calf_len),
                _link(f"{side}_ankle_pitch_link", leg["ankle_pitch_link_mass"], (0, 0, 0), small),
            ),
            (
                "ankle_roll",
                f"{side}_ankle_pitch_link",
                f"{side}_foot",
                (0, 0, 0),
                _link(
                    f"{side}_foot",
                    leg["foot_mass"],
                    (p.sole_offset_x, 0, -(ankle_h - sole_t) / 2),
                    _box_inertia(leg["foot_mass"], foot_size),
                ),
            ),
        ]
        for kind, parent, child, origin, link_xml in chain:
            i = JOINT_NAMES.index(f"{side}_{kind}")
            limits = (p.lower[i], p.upper[i], p.max_torque[i], p.max_velocity[i])
            axis = raw["joints"][kind]["axis"]
            parts.append(link_xml)
            parts.append(_joint(f"{side}_{kind}", parent, child, origin, axis, limits))
        # The sole link carries the contact box and sits under the 6-axis F/T sensor (the fixed
        # sole joint). Its inertial origin is its frame origin, so pybullet's link frame (the
        # inertial frame) is the sole frame itself.
        sole_box = (p.sole_length, p.sole_width, sole_t)
        parts.append(
            _link(
                SOLE_LINKS[side],
                leg["sole_mass"],
                (0, 0, 0),
                small,
                ((0, 0, sole_t / 2), sole_box),
                "0.2 0.2 0.2 1",
            )
        )
        parts.append(
            _joint(
                SOLE_JOINTS[side], f"{side}_foot", SOLE_LINKS[side], (p.sole_offset_x, 0, -ankle_h)
            )
        )
    parts.append("</robot>")
    return "\n".join(parts)


@cache
def urdf_path(params_path: str | None = None) -> Path:
    """Write the generated URDF once per content (pybullet needs a file) and return its path."""
    text = generate_urdf(load_params(params_path))
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    out = Path(tempfile.gettempdir()) / f"gss-gorobot2-{digest}.urdf"
    if not out.exists() or out.read_text() != text:
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(out)
    return out
