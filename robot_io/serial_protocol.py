"""The framed binary protocol between the upper computer (host) and the robot / platform devices.

docs/serial-protocol.md is the reference; this module is its executable form, shared by the host
(`serial_plant`) and the device side (`emulator`) so the two can never disagree on a byte.

Frame (little-endian)::

    sync 0xA5 0x5A | length u16 | type u8 | seq u16 | payload (length bytes) | crc32 u32

The CRC (zlib.crc32, IEEE 802.3) covers length..payload. Every type has exactly one payload
length, so a corrupt length or type is rejected as soon as the 7 header bytes are in and the
parser resynchronises on the next sync instead of waiting for a bogus frame. Payloads are numpy
structured records (fixed layouts, float32 or integer fields); nothing off the link is ever
unpickled or evaluated.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Protocol

import numpy as np

from robot_io.robot_model import CONTROL_DT

SYNC = b"\xa5\x5a"
_HEAD = struct.Struct("<2sHBH")  # sync, payload length, type, sequence
_CRC = struct.Struct("<I")
HEADER_SIZE = _HEAD.size  # 7
CRC_SIZE = _CRC.size  # 4
OVERHEAD = HEADER_SIZE + CRC_SIZE
PROTOCOL_VERSION = 1
CONTROL_PERIOD_US = round(CONTROL_DT * 1e6)  # the wire carries the period in whole µs
DEFAULT_BAUDRATE = 921600
N_JOINTS = 12
N_PLATFORM_AXES = 2  # the 2-DOF experimental platform: roll (θ_P1) and pitch (θ_P2)
ENCODER_INVALID = np.iinfo(np.int32).min  # an encoder that cannot report (NaN on the host)
SEQ_MOD = 1 << 16


class MsgType(IntEnum):
    """Message type ids; host-to-device below 0x80, device-to-host from 0x80."""

    HELLO = 0x01
    RESET = 0x02
    JOINT_CMD = 0x03
    ENABLE = 0x04
    DISABLE = 0x05
    ESTOP = 0x06
    STATS_REQ = 0x07
    PLATFORM_TARGET = 0x10
    INFO = 0x81
    TELEMETRY = 0x82
    STATUS = 0x83
    EVENT = 0x84
    STATS = 0x85
    PLATFORM_TELEMETRY = 0x90


class Status(IntFlag):
    """Device status flags carried by every reply (u16)."""

    ENABLED = 0x0001  # motion commands are being followed
    WATCHDOG = 0x0002  # latched: commands stopped for the watchdog silence; holding posture
    ESTOP = 0x0004  # latched: emergency stop; holding posture until ENABLE
    CLAMPED = 0x0008  # the device had to clamp the last command (the host should have)
    FAULT = 0x0010  # latched: device fault (servo, sensor; emulator: plant exception)
    REFUSED = 0x0020  # the command this reply answers was not executed
    FALLEN = 0x0040  # device-side fall detection (emulator: the simulator's failure judge)
    NOT_READY = 0x0080  # no RESET since the session started

    @property
    def latched(self) -> Status:
        return self & (Status.WATCHDOG | Status.ESTOP | Status.FAULT)


class Device(IntEnum):
    ROBOT = 1
    PLATFORM = 2


class Feature(IntFlag):
    """Capabilities a device announces in INFO."""

    EMULATED = 0x1  # a simulator, not hardware
    OWN_PLATFORM_MOTION = 0x2  # the platform moves on its own program; host targets not used


_F4 = "<f4"
_REPLY = [("ack_seq", "<u2"), ("status", "<u2")]  # every reply starts with these
_EMPTY = np.dtype([])

PARSER_COUNTERS = ("frames", "junk_bytes", "unknown_type", "bad_length", "bad_crc", "truncated")
SEQ_COUNTERS = ("duplicate_seq", "out_of_order", "seq_gap")
LINK_COUNTERS = PARSER_COUNTERS + SEQ_COUNTERS + ("bad_payload", "unexpected")
DEVICE_COUNTERS = LINK_COUNTERS + ("refused", "clamped", "watchdog_trips")

PAYLOADS: dict[MsgType, np.dtype] = {
    MsgType.HELLO: np.dtype([("version", "<u2"), ("reserved", "<u2")]),
    MsgType.RESET: np.dtype(
        [
            ("posture", _F4, N_JOINTS),  # rad
            ("platform_pose", _F4, 6),  # m, rad (emulator with host-driven platform only)
            ("stance", "u1"),  # bit 0 left, bit 1 right; 0 = device default
            ("rng_has_uint32", "u1"),  # sensor-noise generator (emulator only): PCG64 state
            ("reserved", "<u2"),
            ("rng_uinteger", "<u4"),
            ("rng_state", "<u8", 2),  # low, high 64 bits
            ("rng_inc", "<u8", 2),
        ]
    ),
    MsgType.JOINT_CMD: np.dtype([("pos", _F4, N_JOINTS), ("vel", _F4, N_JOINTS)]),
    MsgType.ENABLE: _EMPTY,
    MsgType.DISABLE: _EMPTY,
    MsgType.ESTOP: _EMPTY,
    MsgType.STATS_REQ: _EMPTY,
    MsgType.PLATFORM_TARGET: np.dtype(
        [
            ("angle", _F4, N_PLATFORM_AXES),
            ("rate", _F4, N_PLATFORM_AXES),
            ("accel", _F4, N_PLATFORM_AXES),
        ]
    ),
    MsgType.INFO: np.dtype(
        _REPLY
        + [
            ("version", "<u2"),
            ("device", "u1"),
            ("n_axes", "u1"),
            ("period_us", "<u4"),
            ("watchdog_ms", "<u2"),
            ("features", "<u2"),
            ("encoder_lsb", "<f8"),  # rad per encoder count (0 for the platform)
        ]
    ),
    MsgType.TELEMETRY: np.dtype(
        _REPLY
        + [
            ("tick", "<u4"),
            ("encoder", "<i4", N_JOINTS),  # counts of encoder_lsb
            ("gyro", _F4, 3),  # rad/s, torso frame
            ("accel", _F4, 3),  # m/s², specific force, torso frame
            ("ft", _F4, (2, 6)),  # N, N·m: left, right sole wrench (force, torque)
            ("failure", "u1"),  # fall reason code (emulator: robot_io.plant_types FAILURE_*)
            ("reserved", "u1", 3),
        ]
    ),
    MsgType.STATUS: np.dtype(_REPLY + [("tick", "<u4")]),
    MsgType.EVENT: np.dtype(_REPLY + [("tick", "<u4")]),
    MsgType.STATS: np.dtype(_REPLY + [("counters", "<u4", len(DEVICE_COUNTERS))]),
    MsgType.PLATFORM_TELEMETRY: np.dtype(
        _REPLY
        + [
            ("tick", "<u4"),
            ("angle", _F4, N_PLATFORM_AXES),  # rad
            ("rate", _F4, N_PLATFORM_AXES),  # rad/s
        ]
    ),
}
PAYLOAD_SIZES: dict[int, int] = {int(t): dt.itemsize for t, dt in PAYLOADS.items()}
REPLY_TYPES = frozenset(t for t in MsgType if t >= 0x80)


class ProtocolError(ValueError):
    """A payload that does not fit its message type."""


def frame_size(mtype: MsgType) -> int:
    """Bytes on the wire of one frame of this type."""
    return OVERHEAD + PAYLOAD_SIZES[int(mtype)]


def pack(mtype: MsgType, **fields: object) -> bytes:
    """Payload bytes of `mtype` from named fields (numbers are cast; missing fields are 0)."""
    dt = PAYLOADS[mtype]
    rec = np.zeros((), dtype=dt)
    for name, value in fields.items():
        if dt.names is None or name not in dt.names:
            raise ProtocolError(f"{mtype.name} has no field {name!r}")
        rec[name] = value
    return rec.tobytes()


def unpack(mtype: int, payload: bytes) -> np.void:
    """The payload as a read-only structured record (field access by name)."""
    dt = PAYLOADS[MsgType(mtype)]
    if len(payload) != dt.itemsize:
        raise ProtocolError(f"{MsgType(mtype).name}: {len(payload)} bytes, expected {dt.itemsize}")
    return np.frombuffer(payload, dtype=dt, count=1)[0]


def encode_frame(mtype: MsgType, seq: int, payload: bytes = b"") -> bytes:
    """One complete frame: header, payload, CRC-32."""
    size = PAYLOAD_SIZES.get(int(mtype))
    if size is None or len(payload) != size:
        raise ProtocolError(f"type {mtype!r}: payload of {len(payload)} bytes, expected {size}")
    body = _HEAD.pack(SYNC, size, int(mtype), seq % SEQ_MOD) + payload
    return body + _CRC.pack(zlib.crc32(body[2:]))


@dataclass(frozen=True, slots=True)
class Frame:
    """A frame that passed sync, header and CRC checks (its payload is not yet validated)."""

    type: int
    seq: int
    payload: bytes

    def fields(self) -> np.void:
        return unpack(self.type, self.payload)

    def reply_head(self) -> tuple[int, Status]:
        """(ack_seq, status) of a reply frame."""
        ack, status = struct.unpack_from("<HH", self.payload)
        return ack, Status(status)


def new_counters(names: tuple[str, ...] = LINK_COUNTERS) -> dict[str, int]:
    return dict.fromkeys(names, 0)


class StreamParser:
    """Incremental frame parser: feed it any chunks of bytes, get whole valid frames back.

    Bad input is counted per kind and dropped, never returned: `junk_bytes` (bytes skipped while
    hunting for sync), `unknown_type`, `bad_length` (length field does not match the type),
    `bad_crc`, `truncated` (a frame cut short: it fails its CRC and a sync lies inside it, or
    the stream ends inside it). While a frame is incomplete the parser looks ahead for a complete
    valid frame behind it, so a false sync in noise can never hold back real frames.
    """

    def __init__(
        self, counters: dict[str, int] | None = None, sizes: dict[int, int] | None = None
    ) -> None:
        self.counters = counters if counters is not None else new_counters(PARSER_COUNTERS)
        for name in PARSER_COUNTERS:
            self.counters.setdefault(name, 0)
        self._sizes = PAYLOAD_SIZES if sizes is None else sizes
        self._buf = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held back, waiting for the rest of a frame."""
        return len(self._buf)

    def needed(self) -> int:
        """Bytes still missing from the frame at the head of the buffer (at least 1)."""
        buf = self._buf
        if len(buf) >= HEADER_SIZE and buf[:2] == SYNC:
            size = self._sizes.get(buf[4])
            if size is not None:
                return max(1, HEADER_SIZE + size + CRC_SIZE - len(buf))
        return max(1, HEADER_SIZE - len(buf))

    def _header_size(self, pos: int) -> int | None:
        """Payload size if a plausible header starts at `pos`, else None."""
        _, length, mtype, _ = _HEAD.unpack_from(self._buf, pos)
        size = self._sizes.get(mtype)
        return size if size == length else None

    def _syncs(self, lo: int, hi: int):
        buf = self._buf
        pos = buf.find(SYNC, lo, hi)
        while pos >= 0:
            yield pos
            pos = buf.find(SYNC, pos + 1, hi)

    def _complete_after(self, lo: int) -> int | None:
        """First position >= lo where a complete, CRC-valid frame lies in the buffer."""
        n = len(self._buf)
        for pos in self._syncs(lo, n):
            if pos + HEADER_SIZE > n:
                return None
            size = self._header_size(pos)
            if size is None:
                continue
            end = pos + HEADER_SIZE + size + CRC_SIZE
            if end <= n and self._crc_ok(pos, end):
                return pos
        return None

    def _crc_ok(self, pos: int, end: int) -> bool:
        view = memoryview(self._buf)
        try:
            return (
                zlib.crc32(view[pos + 2 : end - CRC_SIZE])
                == _CRC.unpack_from(view, end - CRC_SIZE)[0]
            )
        finally:
            view.release()

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add bytes; return the frames completed by them, in order."""
        buf, c = self._buf, self.counters
        buf += data
        out: list[Frame] = []
        while buf:
            start = buf.find(SYNC)
            if start < 0:
                keep = 1 if buf[-1] == SYNC[0] else 0  # maybe the first half of a sync
                c["junk_bytes"] += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                c["junk_bytes"] += start
                del buf[:start]
            if len(buf) < HEADER_SIZE:
                break
            _, length, mtype, seq = _HEAD.unpack_from(buf)
            size = self._sizes.get(mtype)
            if size is None or size != length:
                c["unknown_type" if size is None else "bad_length"] += 1
                del buf[:2]
                continue
            end = HEADER_SIZE + size + CRC_SIZE
            if len(buf) < end:
                nxt = self._complete_after(2)
                if nxt is None:
                    break  # wait for the rest
                c["truncated"] += 1
                del buf[:nxt]
                continue
            if not self._crc_ok(0, end):
                # A sync inside the failed frame: another frame started there, this one was cut
                # short. Resynchronise on it even if its header is damaged too, so that the next
                # frame is judged (and counted) on its own.
                nxt = buf.find(SYNC, 2, end)
                if nxt >= 0:
                    c["truncated"] += 1
                    del buf[:nxt]
                else:
                    c["bad_crc"] += 1
                    del buf[:end]
                continue
            out.append(Frame(mtype, seq, bytes(buf[HEADER_SIZE : end - CRC_SIZE])))
            c["frames"] += 1
            del buf[:end]
        return out

    def flush(self) -> None:
        """Drop whatever is held back (end of stream): a partial frame counts as truncated."""
        if self._buf:
            if self._buf[:2] == SYNC:
                self.counters["truncated"] += 1
            else:
                self.counters["junk_bytes"] += len(self._buf)
            self._buf.clear()


class SeqTracker:
    """Accepts each sender's sequence numbers only forwards (u16, modulo 2**16).

    A repeat is `duplicate_seq`, one from behind (up to half the ring) is `out_of_order`; both are
    dropped. A jump forward is accepted and the frames it skipped are added to `seq_gap`.
    """

    def __init__(self, counters: dict[str, int]) -> None:
        self.counters = counters
        for name in SEQ_COUNTERS:
            counters.setdefault(name, 0)
        self.last: int | None = None

    def restart(self, seq: int) -> None:
        """A new session (HELLO / INFO) starts the count afresh at `seq`."""
        self.last = seq

    def accept(self, seq: int) -> bool:
        if self.last is None:
            self.last = seq
            return True
        d = (seq - self.last) % SEQ_MOD
        if d == 0:
            self.counters["duplicate_seq"] += 1
            return False
        if d >= SEQ_MOD // 2:
            self.counters["out_of_order"] += 1
            return False
        self.counters["seq_gap"] += d - 1
        self.last = seq
        return True


# ------------------------------------------------------------------------- value conversions


def encoder_counts(joint_pos: np.ndarray, lsb: float) -> np.ndarray:
    """Joint angles (rad) as int32 encoder counts; NaN or out of range gives ENCODER_INVALID."""
    counts = np.round(np.asarray(joint_pos, dtype=np.float64) / lsb)
    bad = ~np.isfinite(counts) | (np.abs(counts) >= 2**31 - 1)
    out = np.where(bad, 0.0, counts).astype(np.int32)
    out[bad] = ENCODER_INVALID
    return out


def encoder_angles(counts: np.ndarray, lsb: float) -> np.ndarray:
    """int32 counts back to rad; exact for angles that are whole multiples of lsb."""
    counts = np.asarray(counts)
    angles = counts.astype(np.float64) * lsb
    angles[counts == ENCODER_INVALID] = np.nan
    return angles


def rng_fields(gen: np.random.Generator) -> dict[str, object]:
    """RESET fields carrying a PCG64 generator's exact state (plain integers, no pickling).

    Another bit generator is replaced by a PCG64 seeded from it, so the stream still follows the
    caller's seed.
    """
    bg = gen.bit_generator
    if not isinstance(bg, np.random.PCG64):
        bg = np.random.PCG64(int(gen.integers(2**63)))
    st = bg.state
    mask = (1 << 64) - 1
    s, inc = st["state"]["state"], st["state"]["inc"]
    return {
        "rng_has_uint32": st["has_uint32"],
        "rng_uinteger": st["uinteger"],
        "rng_state": [s & mask, s >> 64],
        "rng_inc": [inc & mask, inc >> 64],
    }


def rng_from_fields(rec: np.void) -> np.random.Generator:
    """The generator a RESET record carries (emulator side)."""
    s = int(rec["rng_state"][0]) | int(rec["rng_state"][1]) << 64
    inc = int(rec["rng_inc"][0]) | int(rec["rng_inc"][1]) << 64
    bg = np.random.PCG64()
    bg.state = {
        "bit_generator": "PCG64",
        "state": {"state": s, "inc": inc},
        "has_uint32": int(rec["rng_has_uint32"]),
        "uinteger": int(rec["rng_uinteger"]),
    }
    return np.random.Generator(bg)


def stance_mask(stance: tuple[str, ...] | None) -> int:
    """RESET stance bits from leg names ("L", "R"); None means the device default (0)."""
    if stance is None:
        return 0
    bits = {"L": 1, "R": 2}
    if not stance or any(leg not in bits for leg in stance):
        raise ValueError(f"stance must be a non-empty subset of ('L', 'R'), got {stance}")
    return sum(bits[leg] for leg in set(stance))


def stance_from_mask(mask: int) -> tuple[str, ...] | None:
    legs = tuple(leg for leg, bit in (("L", 1), ("R", 2)) if mask & bit)
    return legs or None


class PlatformLimits(Protocol):
    """± limits per platform pose axis [x, y, z, roll, pitch, yaw] (m, rad, per s, per s²).

    Host and device clamp platform values to them. The caller passes them in (a platform_sim
    preset is one), so robot_io does not depend on the platform package.
    """

    @property
    def amplitude(self) -> np.ndarray: ...

    @property
    def max_vel(self) -> np.ndarray: ...

    @property
    def max_acc(self) -> np.ndarray: ...
