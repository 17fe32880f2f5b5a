"""The real robot (and the 2-DOF platform) over a serial link, with the PybulletPlant interface.

Why a plant and not a driver: the stabilizer, the episode runner and the launcher only know
`reset`/`step`/`close` returning `SensorReading`s, so hardware (or the pty emulator) slots in with
one `make_plant("serial:PORT")`. The link is lock-step at 200 Hz: `step()` sends one joint
command, the device applies it for one 5 ms tick and answers with telemetry. Anything that stops
that exchange — no reply in time, a closed port, a device fault, e-stop or watchdog — ends the run
with a `SerialPlantError` that says what happened. Commands are clamped to the joint limits here,
before they leave the computer; the device checks again.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import serial

from robot_io import serial_protocol as sp
from robot_io.frames import AXIS_NAMES
from robot_io.kinematics import RobotKinematics, standing_posture
from robot_io.plant_types import FAILURE_NONE, FAILURE_REASONS, SensorReading
from robot_io.robot_model import CONTROL_DT, JOINT_NAMES, RobotParams, load_params
from robot_io.serial_protocol import Device, Frame, MsgType, PlatformLimits, Status

log = logging.getLogger(__name__)

READ_SLICE = 0.02  # s: pyserial read timeout; bounds how far a deadline can be overrun


class SerialPlantError(RuntimeError):
    """The serial run cannot go on (base class: catch this in launchers)."""


class SerialLinkError(SerialPlantError):
    """The link itself failed: port cannot be opened, closed, lost, silent or talking nonsense."""


class DeviceError(SerialPlantError):
    """The device refused or could not execute: e-stop, watchdog, fault, not reset."""

    def __init__(self, message: str, status: Status) -> None:
        super().__init__(message)
        self.status = status


def describe(status: Status) -> str:
    """Human-readable status flags, e.g. 'ENABLED|CLAMPED' or 'none'."""
    names = [f.name for f in Status if f in status and f.name]
    return "|".join(names) if names else "none"


def refusal_message(status: Status, what: str, watchdog_ms: float) -> str:
    """Why a device refused, worded for the operator."""
    if Status.ESTOP in status:
        return f"{what}: device is in emergency stop, holding posture; call enable() to resume"
    if Status.FAULT in status:
        return f"{what}: device fault, holding posture; call enable() to clear"
    if Status.WATCHDOG in status:
        return (
            f"{what}: device watchdog tripped (no command for {watchdog_ms:g} ms), holding "
            "posture; call enable() to resume"
        )
    if Status.NOT_READY in status:
        return f"{what}: device has not been reset; call reset() first"
    return f"{what}: device refused the command (status {describe(status)}); call enable()"


class Clamp:
    """Clips one commanded quantity to its limits, counts every clip and warns once per axis."""

    def __init__(
        self,
        what: str,
        names: tuple[str, ...],
        lower: np.ndarray,
        upper: np.ndarray,
        unit: str | tuple[str, ...],
    ) -> None:
        self.what, self.names = what, names
        self.units = (unit,) * len(names) if isinstance(unit, str) else unit
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.counts = np.zeros(len(names), dtype=np.int64)
        self._warned = np.zeros(len(names), dtype=bool)

    def __call__(self, values: np.ndarray) -> np.ndarray:
        out = np.clip(values, self.lower, self.upper)
        hit = out != values
        if hit.any():
            self.counts += hit
            for i in np.flatnonzero(hit & ~self._warned):
                self._warned[i] = True
                log.warning(
                    "%s %s command %.4g %s outside [%.4g, %.4g]: clamped (further clamps of "
                    "this axis are counted, not logged)",
                    self.names[i],
                    self.what,
                    values[i],
                    self.units[i],
                    self.lower[i],
                    self.upper[i],
                )
        return out

    def report(self) -> dict[str, int]:
        """Clamp count per axis, only the axes that were clamped."""
        return {n: int(c) for n, c in zip(self.names, self.counts, strict=True) if c}


class SerialLink:
    """One framed, sequenced connection to one device over pyserial (host side).

    Opening the link performs the HELLO/INFO handshake, so a constructed link is a live session.
    """

    def __init__(
        self,
        port: str,
        device: Device,
        baudrate: int = sp.DEFAULT_BAUDRATE,
        reply_timeout: float = 0.25,
        hello_timeout: float = 2.0,
    ) -> None:
        self.port = port
        self.reply_timeout = reply_timeout
        self.counters = sp.new_counters(sp.LINK_COUNTERS + ("stale_replies", "events"))
        self._parser = sp.StreamParser(self.counters)
        self._seq_in = sp.SeqTracker(self.counters)
        self._seq_out = 0
        self._frames: deque[Frame] = deque()
        self.status = Status(0)
        self.on_event = None  # callable(Status) for unsolicited EVENT frames
        try:
            self._ser: serial.Serial | None = serial.Serial(
                port, baudrate, timeout=READ_SLICE, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SerialLinkError(f"cannot open serial port {port}: {exc}") from exc
        try:
            self._ser.reset_input_buffer()  # whatever a previous session left behind
            frame = self.request(
                MsgType.HELLO,
                sp.pack(MsgType.HELLO, version=sp.PROTOCOL_VERSION),
                (MsgType.INFO,),
                hello_timeout,
                what="handshake",
            )
            self.info = frame.fields()
            if int(self.info["version"]) != sp.PROTOCOL_VERSION:
                raise SerialLinkError(
                    f"device on {port} speaks protocol {int(self.info['version'])}, "
                    f"this host {sp.PROTOCOL_VERSION}"
                )
            if int(self.info["device"]) != device:
                raise SerialLinkError(
                    f"device on {port} is a {_device_name(int(self.info['device']))}, "
                    f"expected the {device.name.lower()}"
                )
        except BaseException:
            self.close()
            raise

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    @property
    def features(self) -> sp.Feature:
        return sp.Feature(int(self.info["features"]))

    def _lost(self, exc: Exception) -> SerialLinkError:
        self.close()
        return SerialLinkError(f"serial link to {self.port} lost: {exc}")

    def send(self, mtype: MsgType, payload: bytes = b"") -> int:
        """Write one frame; returns its sequence number."""
        if self._ser is None:
            raise SerialLinkError(f"serial link to {self.port} is closed")
        seq = self._seq_out
        self._seq_out = (seq + 1) % sp.SEQ_MOD
        try:
            self._ser.write(sp.encode_frame(mtype, seq, payload))
        except (serial.SerialException, OSError) as exc:
            raise self._lost(exc) from exc
        return seq

    def _next_frame(self, deadline: float, want: int) -> Frame | None:
        ser = self._ser
        while not self._frames:
            if ser is None:
                raise SerialLinkError(f"serial link to {self.port} is closed")
            if time.monotonic() >= deadline:
                return None
            try:
                data = ser.read(max(self._parser.needed(), ser.in_waiting, want))
            except (serial.SerialException, OSError) as exc:
                raise self._lost(exc) from exc
            want = 1
            if data:
                self._frames.extend(self._parser.feed(data))
        return self._frames.popleft()

    def request(
        self,
        mtype: MsgType,
        payload: bytes,
        reply_types: tuple[MsgType, ...],
        timeout: float | None = None,
        what: str | None = None,
    ) -> Frame:
        """Send one frame and wait for the reply that acknowledges it (lock-step)."""
        seq = self.send(mtype, payload)
        timeout = self.reply_timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        want = min(sp.frame_size(t) for t in reply_types)
        while True:
            frame = self._next_frame(deadline, want)
            if frame is None:
                raise SerialLinkError(
                    f"serial link to {self.port} lost: no reply to {what or mtype.name} "
                    f"within {timeout * 1000:g} ms"
                )
            want = 1
            if frame.type not in sp.REPLY_TYPES:
                self.counters["unexpected"] += 1
                continue
            ack, status = frame.reply_head()  # every reply type is at least these 4 bytes
            if frame.type == MsgType.INFO and ack == seq:
                self._seq_in.restart(frame.seq)  # a new session: the device's count restarts
            elif not self._seq_in.accept(frame.seq):
                continue
            self.status = status
            if frame.type == MsgType.EVENT:
                self.counters["events"] += 1
                if self.on_event is not None:
                    self.on_event(status)
                continue
            if ack != seq or frame.type not in reply_types:
                self.counters["stale_replies"] += 1
                continue
            return frame

    def device_counters(self) -> dict[str, int]:
        """The device's own counters (STATS), by name."""
        frame = self.request(MsgType.STATS_REQ, b"", (MsgType.STATS,), what="statistics request")
        values = frame.fields()["counters"]
        return {n: int(v) for n, v in zip(sp.DEVICE_COUNTERS, values, strict=True)}

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass


def _device_name(kind: int) -> str:
    try:
        return Device(kind).name.lower()
    except ValueError:
        return f"unknown device (kind {kind})"


def _control(link: SerialLink, mtype: MsgType, what: str) -> Status:
    frame = link.request(mtype, b"", (MsgType.STATUS,), what=what)
    return frame.reply_head()[1]


def _units(per: str) -> tuple[str, ...]:
    return tuple(("m" if i < 3 else "rad") + per for i in range(6))


@dataclass
class SerialPlantConfig:
    """Link settings; `control_dt` comes from the device (INFO) and must be 5 ms."""

    port: str
    platform_port: str | None = None
    baudrate: int = sp.DEFAULT_BAUDRATE
    reply_timeout: float = 0.25  # s, per lock-step tick
    reset_timeout: float = 10.0  # s, the device settles the robot before answering
    control_dt: float = CONTROL_DT


@dataclass
class PlatformReading:
    """What the 2-DOF platform reports: its angles and rates now (roll, pitch)."""

    tick: int
    angle: np.ndarray  # (2,) rad
    rate: np.ndarray  # (2,) rad/s
    status: Status


class SerialPlatform:
    """Host client of the 2-DOF experimental platform: angle targets in, angles out.

    Targets are clamped to `limits` before they are sent (the callers pass platform_sim's preset
    `platform-2dof`: ±20°, ±40°/s, ±60°/s²); axes the platform does not have (x, y, z, yaw) have
    zero limits and are clamped to 0.
    """

    def __init__(
        self,
        port: str,
        limits: PlatformLimits,
        baudrate: int = sp.DEFAULT_BAUDRATE,
        reply_timeout: float = 0.25,
    ) -> None:
        self.limits = p = limits
        self._clamps = (
            Clamp("platform pose", AXIS_NAMES, -p.amplitude, p.amplitude, _units("")),
            Clamp("platform rate", AXIS_NAMES, -p.max_vel, p.max_vel, _units("/s")),
            Clamp("platform acceleration", AXIS_NAMES, -p.max_acc, p.max_acc, _units("/s²")),
        )
        self.link = SerialLink(port, Device.PLATFORM, baudrate, reply_timeout)
        try:
            self.enable()
        except BaseException:
            self.link.close()
            raise

    @property
    def clamped(self) -> int:
        return int(sum(c.counts.sum() for c in self._clamps))

    def clamp_report(self) -> dict[str, dict[str, int]]:
        return {c.what: c.report() for c in self._clamps if c.counts.any()}

    def target(self, pose: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> PlatformReading:
        """Send the platform state for the end of the next robot tick; returns the platform now."""
        values = []
        for clamp, v in zip(self._clamps, (pose, vel, acc), strict=True):
            v = np.asarray(v, dtype=np.float64)
            if v.shape != (6,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{clamp.what} must be 6 finite values")
            values.append(clamp(v)[3:5])
        payload = sp.pack(MsgType.PLATFORM_TARGET, angle=values[0], rate=values[1], accel=values[2])
        frame = self.link.request(
            MsgType.PLATFORM_TARGET, payload, (MsgType.PLATFORM_TELEMETRY,), what="platform target"
        )
        rec = frame.fields()
        status = Status(int(rec["status"]))
        if status & (Status.REFUSED | Status.FAULT):
            raise DeviceError(refusal_message(status, "platform", 0.0), status)
        return PlatformReading(
            int(rec["tick"]),
            rec["angle"].astype(np.float64),
            rec["rate"].astype(np.float64),
            status,
        )

    def enable(self) -> Status:
        return _control(self.link, MsgType.ENABLE, "platform enable")

    def disable(self) -> Status:
        return _control(self.link, MsgType.DISABLE, "platform disable")

    def estop(self) -> Status:
        return _control(self.link, MsgType.ESTOP, "platform emergency stop")

    def close(self) -> None:
        if self.link.is_open:
            try:
                self.disable()
            except SerialPlantError:
                pass
        self.link.close()


class SerialPlant:
    """The robot behind a serial link, offering PybulletPlant's interface.

    `truth` is always None (hardware has no ground truth); `failed` comes from the device's FALLEN
    and FAULT flags. With `platform_port` the platform states given to `step()` are sent to the
    2-DOF platform first, clamped to `platform_limits`; without it they are ignored (the platform
    runs its own program).
    """

    def __init__(
        self,
        port: str,
        *,
        platform_port: str | None = None,
        platform_limits: PlatformLimits | None = None,
        baudrate: int = sp.DEFAULT_BAUDRATE,
        reply_timeout: float = 0.25,
        reset_timeout: float = 10.0,
        params: RobotParams | None = None,
    ) -> None:
        if platform_port is not None and platform_limits is None:
            raise ValueError("a platform port needs the platform's limits (platform_limits)")
        self.config = SerialPlantConfig(port, platform_port, baudrate, reply_timeout, reset_timeout)
        self.params = params or load_params()
        self.kin = RobotKinematics(self.params)
        self.nominal_posture = standing_posture(self.kin)
        p = self.params
        self._pos_clamp = Clamp("position", JOINT_NAMES, p.lower, p.upper, "rad")
        self._vel_clamp = Clamp("velocity", JOINT_NAMES, -p.max_velocity, p.max_velocity, "rad/s")
        self.truth = None
        self.tick = 0
        self.sim_time = 0.0
        self.status = Status(0)
        self.failure_code = FAILURE_NONE
        self.failure_time = float("nan")
        self.device_clamps = 0
        self._push_warned = False
        self._platform_warned = False
        self._ready = False
        self.platform: SerialPlatform | None = None
        self.link = SerialLink(port, Device.ROBOT, baudrate, reply_timeout)
        try:
            info = self.link.info
            if int(info["n_axes"]) != len(JOINT_NAMES):
                raise SerialLinkError(f"device on {port} has {int(info['n_axes'])} joints, not 12")
            if int(info["period_us"]) != sp.CONTROL_PERIOD_US:
                raise SerialLinkError(
                    f"device on {port} runs a {int(info['period_us'])} µs tick, not 5000 µs"
                )
            self.encoder_lsb = float(info["encoder_lsb"])
            self.watchdog_ms = float(info["watchdog_ms"])
            self.link.on_event = self._on_event
            if platform_port is not None:
                self.platform = SerialPlatform(
                    platform_port, platform_limits, baudrate, reply_timeout
                )
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> SerialPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --------------------------------------------------------------------------- state

    @property
    def failed(self) -> bool:
        return bool(self.status & (Status.FALLEN | Status.FAULT))

    @property
    def failure_reason(self) -> str:
        if Status.FAULT in self.status:
            return "device fault"
        return FAILURE_REASONS.get(self.failure_code, f"device failure code {self.failure_code}")

    @property
    def clamped(self) -> int:
        """Host-side clamps so far (every clipped joint value counts once)."""
        return int(self._pos_clamp.counts.sum() + self._vel_clamp.counts.sum())

    def clamp_report(self) -> dict[str, dict[str, int]]:
        """Host-side clamps per quantity and joint."""
        out = {c.what: c.report() for c in (self._pos_clamp, self._vel_clamp) if c.counts.any()}
        if self.platform is not None:
            out.update(self.platform.clamp_report())
        return out

    def device_counters(self) -> dict[str, int]:
        return self.link.device_counters()

    def _on_event(self, status: Status) -> None:
        if Status.WATCHDOG in status:
            log.warning("device on %s: watchdog tripped, holding posture", self.link.port)
        self.status = status

    # --------------------------------------------------------------------------- commands

    def _clamped_command(
        self, joint_pos: np.ndarray, joint_vel: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        pos = np.asarray(joint_pos, dtype=np.float64)
        if pos.shape != (len(JOINT_NAMES),) or not np.all(np.isfinite(pos)):
            raise ValueError("joint position command must be 12 finite values")
        if joint_vel is None:
            vel = np.zeros(len(JOINT_NAMES))
        else:
            vel = np.nan_to_num(np.asarray(joint_vel, dtype=np.float64))
            if vel.shape != (len(JOINT_NAMES),):
                raise ValueError("joint velocity feed-forward must be 12 values")
        return self._pos_clamp(pos), self._vel_clamp(vel)

    def _reading(self, rec: np.void) -> SensorReading:
        status = Status(int(rec["status"]))
        self.status = status
        self.tick = int(rec["tick"])
        self.sim_time = self.tick * self.config.control_dt
        if Status.CLAMPED in status:
            self.device_clamps += 1
            if self.device_clamps == 1:
                log.warning("device on %s clamped a command the host had passed", self.link.port)
        if Status.FALLEN in status and np.isnan(self.failure_time):
            self.failure_code = int(rec["failure"])
            self.failure_time = self.sim_time
        return SensorReading(
            self.tick,
            self.sim_time,
            sp.encoder_angles(rec["encoder"], self.encoder_lsb),
            rec["gyro"].astype(np.float64),
            rec["accel"].astype(np.float64),
            rec["ft"].astype(np.float64),
        )

    def command(
        self, joint_pos: np.ndarray, joint_vel: np.ndarray | None = None
    ) -> tuple[SensorReading | None, Status]:
        """One lock-step tick without judging the outcome: (reading or None, device status).

        The reading is None when the device answered with STATUS only (not reset, or a fault
        before it could step). `step()` is this plus the checks that end a run.
        """
        pos, vel = self._clamped_command(joint_pos, joint_vel)
        payload = sp.pack(MsgType.JOINT_CMD, pos=pos, vel=vel)
        frame = self.link.request(
            MsgType.JOINT_CMD, payload, (MsgType.TELEMETRY, MsgType.STATUS), what="joint command"
        )
        if frame.type == MsgType.STATUS:
            self.status = frame.reply_head()[1]
            return None, self.status
        reading = self._reading(frame.fields())
        return reading, self.status

    def reset(
        self,
        seed: int | np.random.Generator,
        platform_pose: np.ndarray | None = None,
        posture: np.ndarray | None = None,
        stance: tuple[str, ...] | None = None,
    ) -> SensorReading:
        """Servo to `posture` (default: nominal), let the device settle, return tick 0.

        The seed only matters to an emulator (its sensor noise); hardware ignores it.
        """
        joints = self.nominal_posture if posture is None else posture
        pos, _ = self._clamped_command(joints, None)
        pose = np.zeros(6) if platform_pose is None else np.asarray(platform_pose, np.float64)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise ValueError("platform pose must be 6 finite values")
        if self.platform is not None:
            pose = self.platform._clamps[0](pose)
        gen = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        payload = sp.pack(
            MsgType.RESET,
            posture=pos,
            platform_pose=pose,
            stance=sp.stance_mask(stance),
            **sp.rng_fields(gen),
        )
        frame = self.link.request(
            MsgType.RESET,
            payload,
            (MsgType.TELEMETRY, MsgType.STATUS),
            timeout=self.config.reset_timeout,
            what="reset",
        )
        status = frame.reply_head()[1]
        if frame.type == MsgType.STATUS or status & (Status.REFUSED | Status.FAULT):
            self.status = status
            raise DeviceError(refusal_message(status, "reset", self.watchdog_ms), status)
        self.failure_code = FAILURE_NONE
        self.failure_time = float("nan")
        self._ready = True
        return self._reading(frame.fields())

    def step(
        self,
        joint_pos: np.ndarray,
        joint_vel: np.ndarray | None,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        push: np.ndarray | None = None,
    ) -> SensorReading:
        """One 5 ms tick: (platform target,) joint command, telemetry at the end of the tick.

        `platform_*` is the platform state at the END of this tick, as for PybulletPlant; it is
        sent to the platform when one is attached, else ignored. `push` is simulation-only.
        """
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        if push is not None and np.any(push) and not self._push_warned:
            self._push_warned = True
            log.warning("torso push perturbations are simulation-only; ignored over serial")
        if self.platform is not None:
            self.platform.target(platform_pose, platform_vel, platform_acc)
        elif not self._platform_warned and sp.Feature.OWN_PLATFORM_MOTION not in self.link.features:
            self._platform_warned = True
            log.info("no platform link: platform states given to step() are not sent")
        reading, status = self.command(joint_pos, joint_vel)
        if reading is None or status & (Status.REFUSED | Status.FAULT):
            raise DeviceError(
                refusal_message(status, f"tick {self.tick + 1}", self.watchdog_ms), status
            )
        return reading

    def enable(self) -> Status:
        """Clear e-stop / watchdog / fault latches; the device holds posture until commanded."""
        self.status = _control(self.link, MsgType.ENABLE, "enable")
        return self.status

    def disable(self) -> Status:
        """Stop following commands: the device holds the last safe posture."""
        self.status = _control(self.link, MsgType.DISABLE, "disable")
        return self.status

    def estop(self) -> Status:
        """Emergency stop: the device holds posture and refuses motion until enable()."""
        self.status = _control(self.link, MsgType.ESTOP, "emergency stop")
        if self.platform is not None:
            self.platform.estop()
        return self.status

    def close(self) -> None:
        """Leave the device holding posture (DISABLE, best effort) and close the port(s)."""
        if self.link is not None and self.link.is_open:
            try:
                self.disable()
            except SerialPlantError:
                pass
            self.link.close()
        if self.platform is not None:
            self.platform.close()


__all__ = [
    "Clamp",
    "DeviceError",
    "PlatformReading",
    "SerialLink",
    "SerialLinkError",
    "SerialPlant",
    "SerialPlantConfig",
    "SerialPlantError",
    "SerialPlatform",
]
