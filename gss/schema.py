"""The one signal schema: every message's key, its named fields and the binary payload.

The same key serves as the Zenoh key expression, the rerun entity path and the dataset column
prefix, and the same field names give the columns (``names()``), so the three never drift apart.

Payload (little-endian): a 24-byte header then ``spec.size`` float64 values::

    magic b"GS" | schema version u16 | message type id u16 | reserved u16 (0) | tick u64 |
    sim_time f64 | data f64 * size

The header is 24 bytes so the float64 data stays 8-byte aligned for ``np.frombuffer``. Nothing is
ever pickled: a payload off the network is only ever read as this header and float64 numbers.
To add a message, add one row to ``_TABLE`` with a new, never reused type id.

A spec with ``rows`` > 1 may carry 1 to ``rows`` consecutive ticks in one payload, the header
naming the first (``rows_of`` splits it into one message per tick): the platform node sends its
table ahead that way, so the bus carries one platform message per block of ticks instead of one
per tick (docs/timing.md). Recordings hold one row per tick whatever the message carried.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from gss.control.actions import ACTION_NAMES
from gss.estimation.system_variables import VARIABLE_NAMES
from robot_io.frames import AXIS_NAMES as POSE
from robot_io.robot_model import JOINT_NAMES

SCHEMA_VERSION = 6
MAGIC = b"GS"
HEADER = struct.Struct("<2sHHHQd")
HEADER_SIZE = HEADER.size
_F8 = np.dtype("<f8")
_MAX_TICK = 2**64 - 1
NODE_PEERS = ("platform", "stabilizer", "recorder")  # the plant's peers, as sim/status numbers them


class SchemaError(ValueError):
    """A payload or value that does not fit the schema; ``reason`` is a short stable code.

    Reasons: ``too_short``, ``bad_magic``, ``bad_version``, ``unknown_type``, ``bad_length``,
    ``wrong_type``, ``bad_header``, ``non_finite``, ``bad_values``, ``tick_out_of_window``
    (well-formed, but its tick is far from the one the receiver expects: ``check_tick``).
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


JOINTS = JOINT_NAMES  # the robot model owns the joint names and their order
XYZ = ("x", "y", "z")
WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
# POSE (robot_io.frames.AXIS_NAMES): x, y, z and Euler 3-2-1 — 1 about x (roll), 2 about y
# (pitch), 3 about z (yaw); docs/frames.md
QUAT = ("x", "y", "z", "w")
FLIP = ("roll", "pitch")
# The 35 actions (docs/design.md#action-set), in that order (12 joints, torso 6, swing foot 6,
# CoM 3, inertial force 3, moment 3, ZMP 2).
ACTIONS = ACTION_NAMES  # the action set owns the 35 names and their order


@dataclass(frozen=True)
class Field:
    """A named block of ``size`` float64 values; ``labels`` name its components for columns."""

    name: str
    size: int
    labels: tuple[str, ...] = ()
    codes: int = 0  # > 0: every value is an integer code in 0..codes-1 (checked on decode)

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"field name {self.name!r} is not an identifier")
        if self.size < 1:
            raise ValueError(f"field {self.name!r} needs size >= 1")
        if not self.labels:
            labels = XYZ if self.size == 3 else tuple(str(i) for i in range(self.size))
            object.__setattr__(self, "labels", labels)
        if len(self.labels) != self.size or len(set(self.labels)) != self.size:
            raise ValueError(f"field {self.name!r}: {self.size} distinct labels needed")

    def names(self) -> list[str]:
        """Column names: the bare field name for a scalar, ``name.label`` otherwise."""
        if self.size == 1:
            return [self.name]
        return [f"{self.name}.{label}" for label in self.labels]


@dataclass(frozen=True)
class MessageSpec:
    """One message type: key, type id, ordered fields and its NaN policy.

    ``finite_required`` rejects NaN/inf in the data (commands must never carry them); sensor
    messages leave it False because a broken sensor may legitimately report NaN.
    """

    type_id: int
    key: str
    fields: tuple[Field, ...]
    finite_required: bool
    doc: str = ""
    rows: int = 1  # > 1: a payload holds 1..rows consecutive ticks, each `size` values
    size: int = field(init=False)
    slices: Mapping[str, slice] = field(init=False, repr=False)
    coded: tuple[Field, ...] = field(init=False, repr=False)  # the fields of integer codes

    def __post_init__(self) -> None:
        _check_key(self.key)
        slices: dict[str, slice] = {}
        start = 0
        for f in self.fields:
            if f.name in slices:
                raise ValueError(f"{self.key}: duplicate field {f.name!r}")
            slices[f.name] = slice(start, start + f.size)
            start += f.size
        object.__setattr__(self, "size", start)
        object.__setattr__(self, "slices", slices)
        object.__setattr__(self, "coded", tuple(f for f in self.fields if f.codes))
        if self.rows < 1:
            raise ValueError(f"{self.key}: rows must be >= 1")

    @property
    def payload_size(self) -> int:
        """Bytes of a valid payload of this type (of one row, for a spec of several)."""
        return HEADER_SIZE + 8 * self.size

    def names(self) -> list[str]:
        """Flat column names in data order, e.g. ``joint_pos.L_hip_yaw`` or ``gyro.x``."""
        return [n for f in self.fields for n in f.names()]

    def columns(self) -> list[str]:
        """Column names prefixed by the key, e.g. ``robot/sensors/gyro.x``."""
        return [f"{self.key}/{n}" for n in self.names()]

    def zeros(self) -> np.ndarray:
        """A zero data vector of the right size, to fill by field before ``encode``."""
        return np.zeros(self.size)


def _check_key(key: str) -> None:
    chunks = key.split("/")
    if not key or any(not c or any(ch in c for ch in "*$?#") for c in chunks):
        raise ValueError(f"invalid message key {key!r}")


_TABLE: tuple[MessageSpec, ...] = (
    MessageSpec(
        1,
        "robot/sensors",
        (
            Field("joint_pos", 12, JOINTS),
            Field("gyro", 3),
            Field("accel", 3),
            Field("ft_left", 6, WRENCH),
            Field("ft_right", 6, WRENCH),
        ),
        finite_required=False,
        doc="Encoders (rad), torso gyro (rad/s) and specific force (m/s^2), sole wrenches.",
    ),
    MessageSpec(
        2,
        "robot/command",
        (
            Field("joint_pos", 12, JOINTS),
            Field("joint_vel", 12, JOINTS),
            Field("stance", 1, codes=4),
        ),
        finite_required=True,
        doc="Joint position targets (rad) with velocity feed-forward (rad/s), and the stance "
        "the command acts in (gss.control.targets.STANCES): the controller's contact-gated "
        "lift-offs and touchdowns decide which soles form the support zone.",
    ),
    MessageSpec(
        3,
        "platform/state",
        (
            Field("pose", 6, POSE),
            Field("vel", 6, POSE),
            Field("acc", 6, POSE),
            Field("impact", 1),
            Field("push", 3),
        ),
        finite_required=True,
        rows=64,
        doc="Platform pose (m, Euler 3-2-1 rad) and its rates; impact flag; torso push (N). One "
        "message carries 1 to 64 consecutive ticks from the header's on: the platform node "
        "sends its seeded table ahead in blocks.",
    ),
    MessageSpec(
        4,
        "robot/truth",
        (
            Field("base_pos", 3),
            Field("base_quat", 4, QUAT),
            Field("base_lin_vel", 3),
            Field("base_ang_vel", 3),
            Field("joint_pos", 12, JOINTS),
            Field("joint_vel", 12, JOINTS),
            Field("com", 3),
            Field("com_vel", 3),
            Field("zmp", 3),
            Field("flip", 2, FLIP),
            Field("failed", 1),
            Field("failure_code", 1),
        ),
        finite_required=False,
        doc="Simulator ground truth for evaluation only; never fed to the stabilizer.",
    ),
    MessageSpec(
        5,
        "gss/stabilizer",
        (
            Field("active", 35, ACTIONS),
            Field("level", 35, ACTIONS),
            Field("ddtheta", 12, JOINTS),
            Field("q", 35, ACTIONS),
            Field("theta_d", 12, JOINTS),
            Field("stance", 1),
            Field("x", len(VARIABLE_NAMES), VARIABLE_NAMES),
        ),
        finite_required=False,
        doc="One tick of the stabilizer: the selected actions and the formula level of each "
        "(I), the joint accelerations (Δθ̈), the adjustments q, the motion's joint targets "
        "θ^d, the stance (gss.control.targets.STANCES) and the 113 system variables x it "
        "estimated; with the sensors, the transition data.",
    ),
    MessageSpec(
        6,
        "sim/status",
        (
            Field("late_commands", 1),
            Field("ticks", 1),
            Field("rejected", 1),
            Field("lost_peer", 1),
            Field("longest_late", 1),
        ),
        finite_required=True,
        doc="Counters a node publishes, on sim/status or sim/status/<node>; lost_peer is the "
        "1-based index in NODE_PEERS of the peer whose loss ended the plant's run (0: none); "
        "longest_late the longest run of consecutive late commands (ticks).",
    ),
    MessageSpec(
        7,
        "robot/late",
        (Field("command_tick", 1), Field("streak", 1)),
        finite_required=True,
        doc="A real-time tick whose command had not arrived at its deadline (one message per "
        "late tick, none on time): the tick of the command the plant held instead and the "
        "number of late ticks in a row so far.",
    ),
)


def _index(table: tuple[MessageSpec, ...]) -> tuple[dict[str, MessageSpec], dict[int, MessageSpec]]:
    by_key: dict[str, MessageSpec] = {}
    by_id: dict[int, MessageSpec] = {}
    for spec in table:
        if spec.key in by_key or spec.type_id in by_id or not 0 < spec.type_id < 2**16:
            raise ValueError(f"duplicate or invalid key/type id in schema: {spec.key}")
        if spec.rows > 1 and spec.coded:
            raise ValueError(f"{spec.key}: a spec of several rows cannot have coded fields")
        by_key[spec.key] = spec
        by_id[spec.type_id] = spec
    return by_key, by_id


MESSAGES, BY_TYPE_ID = _index(_TABLE)

SENSORS = MESSAGES["robot/sensors"]
COMMAND = MESSAGES["robot/command"]
PLATFORM = MESSAGES["platform/state"]
TRUTH = MESSAGES["robot/truth"]
STABILIZER = MESSAGES["gss/stabilizer"]
STATUS = MESSAGES["sim/status"]
LATE = MESSAGES["robot/late"]


def spec_for_key(key: str) -> MessageSpec | None:
    """The spec a concrete key carries: its exact entry, or the one it is a sub-key of.

    Sub-keys (``sim/status/plant``) let several nodes publish the same type apart.
    """
    spec = MESSAGES.get(key)
    while spec is None and "/" in key:
        key = key.rsplit("/", 1)[0]
        spec = MESSAGES.get(key)
    return spec


class Message:
    """A decoded message: header values and a read-only float64 view of the data."""

    __slots__ = ("spec", "tick", "sim_time", "data")

    def __init__(self, spec: MessageSpec, tick: int, sim_time: float, data: np.ndarray) -> None:
        self.spec = spec
        self.tick = tick
        self.sim_time = sim_time
        self.data = data

    def __getitem__(self, name: str) -> np.ndarray:
        """A field's values (of the first tick, in a message of several: see ``rows_of``)."""
        return self.data[self.spec.slices[name]]

    def as_dict(self) -> dict[str, np.ndarray]:
        """Field name to (view of) values, in field order."""
        return {name: self.data[s] for name, s in self.spec.slices.items()}

    def __repr__(self) -> str:
        return f"Message({self.spec.key!r}, tick={self.tick}, sim_time={self.sim_time})"


def _check_header(tick: int, sim_time: float) -> None:
    if not 0 <= tick <= _MAX_TICK:
        raise SchemaError("bad_header", f"tick {tick} outside uint64")
    if not (math.isfinite(sim_time) and sim_time >= 0.0):
        raise SchemaError("bad_header", f"sim_time {sim_time!r} is not finite and >= 0")


def _non_finite_fields(spec: MessageSpec, data: np.ndarray) -> list[str]:
    rows = data.reshape(-1, spec.size)  # (every tick of a message of several)
    return [n for n, s in spec.slices.items() if not np.isfinite(rows[:, s]).all()]


def encode(
    spec: MessageSpec,
    tick: int,
    sim_time: float,
    values: np.ndarray | Mapping[str, object],
) -> bytes:
    """Payload bytes for one message; ``values`` is the flat data or a dict of every field.

    Raises SchemaError for wrong sizes, missing or unknown fields, a bad header, or non-finite
    values in a spec that requires finite ones (so a NaN command never leaves the process).
    """
    if isinstance(values, Mapping):
        extra = set(values) - set(spec.slices)
        missing = set(spec.slices) - set(values)
        if extra or missing:
            raise SchemaError(
                "bad_values",
                f"{spec.key}: missing {sorted(missing)}, unknown {sorted(extra)}",
            )
        data = np.empty(spec.size, dtype=_F8)
        for name, s in spec.slices.items():
            part = np.asarray(values[name], dtype=_F8).reshape(-1)
            if part.size != s.stop - s.start:
                raise SchemaError(
                    "bad_values",
                    f"{spec.key}.{name}: {part.size} values, expected {s.stop - s.start}",
                )
            data[s] = part
    else:
        data = np.asarray(values, dtype=_F8)
        if spec.rows > 1 and data.ndim == 2 and data.shape[1] == spec.size:
            if not 1 <= len(data) <= spec.rows:
                raise SchemaError(
                    "bad_values", f"{spec.key}: {len(data)} rows, expected 1..{spec.rows}"
                )
            data = data.reshape(-1)
        elif data.shape != (spec.size,):
            raise SchemaError(
                "bad_values", f"{spec.key}: shape {data.shape}, expected ({spec.size},)"
            )
    tick = int(tick)
    sim_time = float(sim_time)
    _check_header(tick, sim_time)
    if spec.finite_required and not np.isfinite(data).all():
        bad = _non_finite_fields(spec, data)
        raise SchemaError("non_finite", f"{spec.key}: non-finite values in {bad}")
    header = HEADER.pack(MAGIC, SCHEMA_VERSION, spec.type_id, 0, tick, sim_time)
    return header + data.tobytes()


def decode(
    payload: bytes | bytearray | memoryview,
    expected_spec: MessageSpec | str | None = None,
) -> Message:
    """Check and decode a payload; ``expected_spec`` (a spec or a key) enforces its type.

    The returned data is a read-only view of ``payload``, not a copy. Raises SchemaError.
    """
    n = len(payload)
    if n < HEADER_SIZE:
        raise SchemaError("too_short", f"{n} bytes, a header needs {HEADER_SIZE}")
    magic, version, type_id, reserved, tick, sim_time = HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise SchemaError("bad_magic", f"magic {magic!r}, expected {MAGIC!r}")
    if version != SCHEMA_VERSION:
        raise SchemaError("bad_version", f"schema version {version}, expected {SCHEMA_VERSION}")
    spec = BY_TYPE_ID.get(type_id)
    if spec is None:
        raise SchemaError("unknown_type", f"message type id {type_id}")
    if expected_spec is not None:
        if isinstance(expected_spec, str):
            key = expected_spec
            expected_spec = spec_for_key(key)
            if expected_spec is None:
                raise SchemaError("wrong_type", f"key {key!r} carries no schema message")
        if spec.type_id != expected_spec.type_id:
            raise SchemaError(
                "wrong_type", f"got {spec.key} (id {type_id}), expected {expected_spec.key}"
            )
    if spec.rows == 1 and n != spec.payload_size:
        raise SchemaError("bad_length", f"{spec.key}: {n} bytes, expected {spec.payload_size}")
    count = (n - HEADER_SIZE) // (8 * spec.size)
    if spec.rows > 1 and not (n == HEADER_SIZE + 8 * spec.size * count and 1 <= count <= spec.rows):
        raise SchemaError(
            "bad_length",
            f"{spec.key}: {n} bytes, expected {HEADER_SIZE} + 1..{spec.rows} rows of "
            f"{8 * spec.size}",
        )
    if reserved != 0:
        raise SchemaError("bad_header", f"reserved header field is {reserved}, expected 0")
    if tick + count - 1 > _MAX_TICK:
        raise SchemaError("bad_header", f"ticks {tick}.. of {count} rows outside uint64")
    if not (math.isfinite(sim_time) and sim_time >= 0.0):
        raise SchemaError("bad_header", f"sim_time {sim_time!r} is not finite and >= 0")
    data = np.frombuffer(payload, dtype=_F8, count=spec.size * count, offset=HEADER_SIZE)
    if data.flags.writeable:  # a bytearray payload: keep the message immutable through us
        data.flags.writeable = False
    if spec.finite_required and not np.isfinite(data).all():
        bad = _non_finite_fields(spec, data)
        raise SchemaError("non_finite", f"{spec.key}: non-finite values in {bad}")
    for f in spec.coded:  # (a spec of several rows has no coded fields: see _index)
        v = data[spec.slices[f.name]]
        if not (np.all(v == np.round(v)) and np.all((v >= 0) & (v < f.codes))):
            raise SchemaError(
                "bad_values", f"{spec.key}.{f.name}: {v} is not a code 0..{f.codes - 1}"
            )
    return Message(spec, tick, sim_time, data)


def rows_of(msg: Message, dt: float) -> list[Message]:
    """One message per tick a message carries: row i is tick ``msg.tick + i`` at
    ``(msg.tick + i) * dt`` (how every node stamps a tick), its data a view; a message of one
    tick comes back as it is."""
    spec, size = msg.spec, msg.spec.size
    if len(msg.data) == size:
        return [msg]
    return [
        Message(spec, msg.tick + i, (msg.tick + i) * dt, msg.data[i * size : (i + 1) * size])
        for i in range(len(msg.data) // size)
    ]


def check_tick(msg: Message, window: tuple[int, int]) -> None:
    """SchemaError unless ``low <= msg.tick <= high``: a well-formed message from far in the
    future (or the past) would otherwise move a node's notion of "the current tick" and stall
    the lock-step, or hide the real messages that follow it as stale repeats."""
    low, high = window
    if not low <= msg.tick <= high:
        raise SchemaError(
            "tick_out_of_window", f"{msg.spec.key}: tick {msg.tick} outside {low}..{high}"
        )
