"""The device side of the serial protocol on a pseudo-terminal, backed by the pybullet plant.

Why: the whole serial path (pyserial, framing, lock-step, watchdog, e-stop, disconnects) must be
testable without the robot. The emulator answers exactly what the robot's upper-level controller
would: it applies each JOINT_CMD for one 5 ms tick of PybulletPlant and answers with telemetry.
Simulated time only advances on JOINT_CMD frames (lock-step), whatever the state; when the
device refuses motion (disabled, e-stop, watchdog, fault) that tick holds the last safe posture.

The platform under the robot moves in one of three ways (docs/serial-protocol.md, section 6):
a trajectory given to the emulator (device-side seeded preset), PLATFORM_TARGET frames from the
host on a second pty (`serve_platform`), or not at all (it stays at the RESET pose).
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from robot_io import serial_protocol as sp
from robot_io.pybullet_plant import PlantConfig, PybulletPlant
from robot_io.robot_model import N_JOINTS, RobotParams
from robot_io.serial_protocol import Device, Feature, Frame, MsgType, PlatformLimits, Status

log = logging.getLogger(__name__)

_NONE = Status(0)
CLAMP_TOLERANCE = 1e-6  # float32 rounding of a value at a limit is not reported as a clamp


@dataclass
class EmulatorConfig:
    """Device settings; `watchdog_ms = 0` disables the watchdog (emulation only)."""

    watchdog_ms: float = 50.0
    sensor_noise: bool = True
    serve_platform: bool = False  # a second pty for the 2-DOF platform, driven by the host

    def __post_init__(self) -> None:
        if not 0 <= self.watchdog_ms <= 60000:
            raise ValueError(f"watchdog must be 0..60000 ms, got {self.watchdog_ms}")


class PlatformSamples(Protocol):
    """A device-side platform trajectory sampled at the control tick (platform_sim's
    PlatformTrajectory is one): pose, rates and accelerations (N, 6), torso push (N, 3)."""

    dt: float
    pose: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    push: np.ndarray

    def __len__(self) -> int: ...


class HostGone(Exception):
    """The host closed its end of a pty."""

    def __init__(self, path: str) -> None:
        super().__init__(path)
        self.path = path


class PtyPort:
    """One pseudo-terminal served by the device: the master fd and the framing state.

    The emulator keeps its own slave fd open until the host's HELLO, so that reads before the
    host connects block instead of failing; after that, EIO on the master means the host left.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.master, slave = os.openpty()
        try:
            tty.setraw(slave)  # no echo, no line editing, no CR/LF translation: binary frames
            self.path = os.ttyname(slave)
        except BaseException:
            os.close(self.master)
            os.close(slave)
            raise
        self._slave: int | None = slave
        self.counters = sp.new_counters(sp.DEVICE_COUNTERS)
        self.parser = sp.StreamParser(self.counters)
        self.seq = sp.SeqTracker(self.counters)
        self.session = False
        self._out = 0
        self.closed = False

    def read_frames(self) -> list[Frame]:
        try:
            data = os.read(self.master, 4096)
        except OSError as exc:
            raise HostGone(self.path) from exc
        if not data:
            raise HostGone(self.path)
        return self.parser.feed(data)

    def accept(self, frame: Frame) -> bool:
        """Session and sequence gate: only a HELLO opens a session; then seq must move on."""
        if frame.type == MsgType.HELLO:
            self.seq.restart(frame.seq)
            if self._slave is not None:
                os.close(self._slave)
                self._slave = None
            self.session = True
            return True
        if not self.session:
            self.counters["unexpected"] += 1
            return False
        return self.seq.accept(frame.seq)

    def wait_for_host(self) -> None:
        """After a host left: hold the slave open again, so the same path serves the next host
        (reads block instead of failing) and only its HELLO opens a new session."""
        if self._slave is None:
            self._slave = os.open(self.path, os.O_RDWR | os.O_NOCTTY)
            tty.setraw(self._slave)
        self.session = False
        self.parser = sp.StreamParser(self.counters)

    def send(self, mtype: MsgType, payload: bytes) -> None:
        data = memoryview(sp.encode_frame(mtype, self._out, payload))
        self._out = (self._out + 1) % sp.SEQ_MOD
        try:
            while data:
                data = data[os.write(self.master, data) :]
        except OSError as exc:
            raise HostGone(self.path) from exc

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self.master)
            if self._slave is not None:
                os.close(self._slave)
                self._slave = None


class Emulator:
    """Robot (and optionally 2-DOF platform) devices on ptys, served by one loop.

    Use `serve()` in the foreground (returns why it stopped) or `start()`/`close()` for a
    background thread; `with Emulator(...) as emu:` starts it and cleans everything up.
    `platform_limits` clamp the RESET platform pose and the host's PLATFORM_TARGET frames.
    """

    def __init__(
        self,
        config: EmulatorConfig | None = None,
        platform_motion: PlatformSamples | None = None,
        params: RobotParams | None = None,
        *,
        platform_limits: PlatformLimits,
    ) -> None:
        self.config = cfg = config or EmulatorConfig()
        if platform_motion is not None and cfg.serve_platform:
            raise ValueError("the platform is driven either by the host or by a device-side motion")
        self.plant = PybulletPlant(PlantConfig(sensor_noise=cfg.sensor_noise), params)
        dt = self.plant.config.control_dt
        if platform_motion is not None and abs(platform_motion.dt - dt) > 1e-12:
            raise ValueError(f"device-side platform motion must be sampled at {dt} s")
        self.motion = platform_motion
        self._limits = platform_limits
        lo, hi = self.plant.params.lower, self.plant.params.upper
        self._pos_limits = (lo, hi)
        self._vmax = self.plant.params.max_velocity
        self._lsb = self.plant.params.sensors.encoder_resolution
        self._ports: list[PtyPort] = []
        self._wake_r, self._wake_w = os.pipe()
        try:
            self.robot = PtyPort("robot")
            self._ports.append(self.robot)
            self.platform: PtyPort | None = None
            if cfg.serve_platform:
                self.platform = PtyPort("platform")
                self._ports.append(self.platform)
        except BaseException:
            self.close()
            raise
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stop_reason: str | None = None
        self.error: BaseException | None = None
        # Robot device state.
        self._ready = False
        self._enabled = False
        self._latched = Status(0)
        self._hold = self.plant.nominal_posture.copy()
        self._deadline: float | None = None
        self._motion_end_logged = False
        # Platform state: (pose, vel, acc) at the end of the last tick, and the next target.
        z = np.zeros(6)
        self._plat = (z, z, z)
        self._plat_next: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._plat_enabled = False
        self._plat_latched = Status(0)

    # ----------------------------------------------------------------------------- public

    @property
    def robot_port(self) -> str:
        return self.robot.path

    @property
    def platform_port(self) -> str | None:
        return None if self.platform is None else self.platform.path

    @property
    def counters(self) -> dict[str, int]:
        return self.robot.counters

    @property
    def tick(self) -> int:
        return self.plant.tick if self._ready else 0

    def serve(self, on_host_gone: Callable[[str], None] | None = None) -> str:
        """Serve until stop() or a host disconnect; returns the reason. Closes the ptys.

        With ``on_host_gone`` a disconnect is only reported (the port's path) and the port waits
        for the next host: a long-running emulator outlives the runs that use it.
        """
        fds = [self._wake_r] + [p.master for p in self._ports]
        try:
            while not self._stop.is_set():
                timeout = 0.5
                if self._deadline is not None:
                    timeout = min(timeout, max(0.0, self._deadline - time.monotonic()))
                ready, _, _ = select.select(fds, [], [], timeout)
                self._check_watchdog()
                if self._wake_r in ready:
                    os.read(self._wake_r, 64)
                for port in self._ports:
                    if port.master in ready:
                        self._serve_port(port, on_host_gone)
            self.stop_reason = "stopped"
        except HostGone as exc:
            self.stop_reason = f"host disconnected from {exc.path}"
            log.info("emulator: %s; stopping", self.stop_reason)
        finally:
            self._close_ports()
        return self.stop_reason

    def _serve_port(self, port: PtyPort, on_host_gone: Callable[[str], None] | None) -> None:
        """Handle what one port has ready; a host that left ends serve() unless it is only to
        be reported."""
        try:
            for frame in port.read_frames():
                self._dispatch(port, frame)
        except HostGone as exc:
            if on_host_gone is None:
                raise
            port.wait_for_host()
            log.info("emulator: host disconnected from %s; waiting for the next", exc.path)
            on_host_gone(exc.path)

    def start(self) -> Emulator:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self._run, name="gss-emulator", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            self.serve()
        except BaseException as exc:  # keep it for the test/caller; the ports are closed
            self.error = exc
            self.stop_reason = f"emulator error: {exc!r}"
            log.exception("emulator stopped by an error")

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the serving thread to end (e.g. after the host disconnects)."""
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._wake_w is not None:
            try:
                os.write(self._wake_w, b"x")
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError("emulator thread did not stop")
            self._thread = None

    def close(self) -> None:
        """Stop serving and release the ptys, the wake pipe and the plant."""
        if getattr(self, "_stop", None) is not None:
            self.stop()
        self._close_ports()
        for name in ("_wake_r", "_wake_w"):
            fd = getattr(self, name)
            if fd is not None:
                os.close(fd)
                setattr(self, name, None)
        self.plant.close()

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _close_ports(self) -> None:
        for port in self._ports:
            port.close()

    # ----------------------------------------------------------------------------- dispatch

    def _dispatch(self, port: PtyPort, frame: Frame) -> None:
        if frame.type in sp.REPLY_TYPES:  # a device never takes replies
            port.counters["unexpected"] += 1
            return
        if not port.accept(frame):
            return
        handlers = self._robot_handlers if port is self.robot else self._platform_handlers
        handler = handlers.get(frame.type)
        if handler is None:
            port.counters["unexpected"] += 1
            return
        handler(self, port, frame)

    def _reply(self, port: PtyPort, mtype: MsgType, ack: int, status: Status, **fields) -> None:
        port.send(mtype, sp.pack(mtype, ack_seq=ack, status=int(status), **fields))

    def _info(self, port: PtyPort, frame: Frame, device: Device, status: Status) -> None:
        robot = device == Device.ROBOT
        features = Feature.EMULATED
        if robot and not self.config.serve_platform:
            features |= Feature.OWN_PLATFORM_MOTION
        self._reply(
            port,
            MsgType.INFO,
            frame.seq,
            status,
            version=sp.PROTOCOL_VERSION,
            device=int(device),
            n_axes=N_JOINTS if robot else sp.N_PLATFORM_AXES,
            period_us=sp.CONTROL_PERIOD_US,
            watchdog_ms=round(self.config.watchdog_ms) if robot else 0,
            features=int(features),
            encoder_lsb=self._lsb if robot else 0.0,
        )

    # ----------------------------------------------------------------------------- robot

    def _robot_status(self, extra: Status = _NONE) -> Status:
        s = self._latched | extra
        if self._enabled and not self._latched:
            s |= Status.ENABLED
        if not self._ready:
            s |= Status.NOT_READY
        elif self.plant.failed:
            s |= Status.FALLEN
        return s

    def _check_watchdog(self) -> None:
        if self._deadline is not None and time.monotonic() >= self._deadline:
            self._deadline = None
            self._latched |= Status.WATCHDOG
            self.robot.counters["watchdog_trips"] += 1
            log.warning("emulator: no command for %g ms; holding posture", self.config.watchdog_ms)
            self._reply(self.robot, MsgType.EVENT, 0, self._robot_status(), tick=self.tick)

    def _status_reply(self, port: PtyPort, frame: Frame, status: Status) -> None:
        self._reply(port, MsgType.STATUS, frame.seq, status, tick=self.tick)

    def _refuse(self, port: PtyPort, frame: Frame, extra: Status = _NONE) -> None:
        port.counters["refused"] += 1
        self._status_reply(port, frame, self._robot_status(Status.REFUSED | extra))

    def _fault(self, port: PtyPort, frame: Frame, exc: Exception) -> None:
        log.error("emulator: plant raised %r; latching FAULT", exc)
        self._latched |= Status.FAULT
        self._deadline = None
        self._refuse(port, frame)

    def _clip(self, values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, bool]:
        out = np.clip(values, lo, hi)
        return out, bool(np.any(np.abs(out - values) > CLAMP_TOLERANCE))

    def _on_hello(self, port: PtyPort, frame: Frame) -> None:
        self._ready = False  # a new host session starts from RESET
        self._enabled = False
        self._deadline = None
        self._info(port, frame, Device.ROBOT, self._robot_status())

    def _on_reset(self, port: PtyPort, frame: Frame) -> None:
        if self._latched & (Status.ESTOP | Status.FAULT):
            self._refuse(port, frame)
            return
        rec = frame.fields()
        posture = rec["posture"].astype(np.float64)
        pose = rec["platform_pose"].astype(np.float64)
        try:
            if not (np.all(np.isfinite(posture)) and np.all(np.isfinite(pose))):
                raise ValueError("non-finite reset values")
            rng = sp.rng_from_fields(rec)
        except (ValueError, TypeError, OverflowError):
            port.counters["bad_payload"] += 1
            self._refuse(port, frame)
            return
        posture, clamped = self._clip(posture, *self._pos_limits)
        if self.motion is not None:
            pose = self.motion.pose[0].copy()
        else:
            pose = np.clip(pose, -self._limits.amplitude, self._limits.amplitude)
        try:
            reading = self.plant.reset(
                rng, platform_pose=pose, posture=posture, stance=sp.stance_from_mask(rec["stance"])
            )
        except Exception as exc:  # noqa: BLE001 - any plant failure is a device fault
            self._fault(port, frame, exc)
            return
        z = np.zeros(6)
        self._plat, self._plat_next = (pose, z, z), None
        self._ready, self._enabled = True, True
        self._latched &= ~Status.WATCHDOG
        self._hold = posture
        self._deadline = None
        self._motion_end_logged = False
        extra = Status.CLAMPED if clamped else Status(0)
        if clamped:
            port.counters["clamped"] += 1
        self._telemetry(port, frame, reading, self._robot_status(extra))

    def _next_platform(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Platform state at the end of the coming tick, and the torso push during it."""
        if self.motion is not None:
            k = self.plant.tick + 1
            m = self.motion
            if k < len(m):
                return m.pose[k], m.vel[k], m.acc[k], m.push[k - 1]
            if not self._motion_end_logged:
                self._motion_end_logged = True
                log.warning("emulator: device-side platform motion ended; platform holds still")
            z = np.zeros(6)
            return m.pose[-1], z, z, None
        if self._plat_next is not None:
            nxt, self._plat_next = self._plat_next, None
        else:
            z = np.zeros(6)
            nxt = (self._plat[0], z, z)  # no new target: the platform stops where it is
        self._plat = nxt
        return (*nxt, None)

    def _on_joint_cmd(self, port: PtyPort, frame: Frame) -> None:
        if not self._ready:
            self._refuse(port, frame)
            return
        rec = frame.fields()
        pos, vel = rec["pos"].astype(np.float64), rec["vel"].astype(np.float64)
        extra = Status(0)
        moving = self._enabled and not self._latched
        if moving and not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
            port.counters["bad_payload"] += 1
            moving = False
        if moving:
            pos, clamped_p = self._clip(pos, *self._pos_limits)
            vel, clamped_v = self._clip(vel, -self._vmax, self._vmax)
            if clamped_p or clamped_v:
                port.counters["clamped"] += 1
                extra |= Status.CLAMPED
            self._hold = pos
        else:
            port.counters["refused"] += 1
            extra |= Status.REFUSED
            pos, vel = self._hold, np.zeros(N_JOINTS)
        pose, pvel, pacc, push = self._next_platform()
        try:
            reading = self.plant.step(pos, vel, pose, pvel, pacc, push)
        except Exception as exc:  # noqa: BLE001 - any plant failure is a device fault
            self._fault(port, frame, exc)
            return
        self._telemetry(port, frame, reading, self._robot_status(extra))
        if moving and self.config.watchdog_ms > 0:
            self._deadline = time.monotonic() + self.config.watchdog_ms / 1000.0

    def _telemetry(self, port: PtyPort, frame: Frame, reading, status: Status) -> None:
        truth = self.plant.truth
        self._reply(
            port,
            MsgType.TELEMETRY,
            frame.seq,
            status,
            tick=reading.tick,
            encoder=sp.encoder_counts(reading.joint_pos, self._lsb),
            gyro=reading.gyro,
            accel=reading.accel,
            ft=reading.ft,
            failure=0 if truth is None else truth.failure_code,
        )

    def _on_enable(self, port: PtyPort, frame: Frame) -> None:
        self._latched = Status(0)
        self._enabled = True
        self._deadline = None  # armed again by the next accepted command
        self._status_reply(port, frame, self._robot_status())

    def _on_disable(self, port: PtyPort, frame: Frame) -> None:
        self._enabled = False
        self._deadline = None
        self._status_reply(port, frame, self._robot_status())

    def _on_estop(self, port: PtyPort, frame: Frame) -> None:
        self._latched |= Status.ESTOP
        self._deadline = None
        log.warning("emulator: emergency stop; holding posture until ENABLE")
        self._status_reply(port, frame, self._robot_status())

    def _on_stats(self, port: PtyPort, frame: Frame) -> None:
        status = self._robot_status() if port is self.robot else self._platform_status()
        counters = [min(port.counters[n], 2**32 - 1) for n in sp.DEVICE_COUNTERS]
        self._reply(port, MsgType.STATS, frame.seq, status, counters=counters)

    _robot_handlers = {
        MsgType.HELLO: _on_hello,
        MsgType.RESET: _on_reset,
        MsgType.JOINT_CMD: _on_joint_cmd,
        MsgType.ENABLE: _on_enable,
        MsgType.DISABLE: _on_disable,
        MsgType.ESTOP: _on_estop,
        MsgType.STATS_REQ: _on_stats,
    }

    # ----------------------------------------------------------------------------- platform

    def _platform_status(self, extra: Status = _NONE) -> Status:
        s = self._plat_latched | extra
        if self._plat_enabled and not self._plat_latched:
            s |= Status.ENABLED
        return s

    def _platform_reply(self, port: PtyPort, frame: Frame, status: Status) -> None:
        pose, vel, _ = self._plat
        self._reply(
            port,
            MsgType.PLATFORM_TELEMETRY,
            frame.seq,
            status,
            tick=self.tick,
            angle=pose[3:5],
            rate=vel[3:5],
        )

    def _on_platform_hello(self, port: PtyPort, frame: Frame) -> None:
        self._plat_enabled = False
        self._info(port, frame, Device.PLATFORM, self._platform_status())

    def _on_platform_target(self, port: PtyPort, frame: Frame) -> None:
        rec = frame.fields()
        values = [rec[k].astype(np.float64) for k in ("angle", "rate", "accel")]
        ok = all(np.all(np.isfinite(v)) for v in values)
        if not ok:
            port.counters["bad_payload"] += 1
        if not (ok and self._plat_enabled and not self._plat_latched):
            port.counters["refused"] += 1
            self._platform_reply(port, frame, self._platform_status(Status.REFUSED))
            return
        lim = self._limits
        state, extra = [], Status(0)
        for v, bound in zip(values, (lim.amplitude, lim.max_vel, lim.max_acc), strict=True):
            full = np.zeros(6)
            full[3:5], clamped = self._clip(v, -bound[3:5], bound[3:5])
            if clamped:
                extra = Status.CLAMPED
            state.append(full)
        if extra:
            port.counters["clamped"] += 1
        self._plat_next = (state[0], state[1], state[2])
        self._platform_reply(port, frame, self._platform_status(extra))

    def _on_platform_enable(self, port: PtyPort, frame: Frame) -> None:
        self._plat_latched = Status(0)
        self._plat_enabled = True
        self._status_reply(port, frame, self._platform_status())

    def _on_platform_disable(self, port: PtyPort, frame: Frame) -> None:
        self._plat_enabled = False
        self._plat_next = None
        self._status_reply(port, frame, self._platform_status())

    def _on_platform_estop(self, port: PtyPort, frame: Frame) -> None:
        self._plat_latched |= Status.ESTOP
        self._plat_next = None  # stop where it is
        self._status_reply(port, frame, self._platform_status())

    _platform_handlers = {
        MsgType.HELLO: _on_platform_hello,
        MsgType.PLATFORM_TARGET: _on_platform_target,
        MsgType.ENABLE: _on_platform_enable,
        MsgType.DISABLE: _on_platform_disable,
        MsgType.ESTOP: _on_platform_estop,
        MsgType.STATS_REQ: _on_stats,
    }


__all__ = ["Emulator", "EmulatorConfig", "HostGone", "PlatformSamples", "PtyPort"]
