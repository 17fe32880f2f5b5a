"""The serial path over real pseudo-terminals: SerialPlant (pyserial) against the emulator.

Every test checks, through the autouse `no_leaks` fixture, that it leaves no thread, child
process or pty descriptor behind. The emulator runs in a thread of this process (the `gss
emulate` test runs it as a child process, killed by its pid if it does not exit).
"""

from __future__ import annotations

import logging
import os
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gss.cli import main
from gss.episode.spec import episode_rngs
from platform_sim.motion import generate_motion
from platform_sim.presets import DEVICE_PRESET, get_preset
from robot_io import serial_protocol as sp
from robot_io.emulator import Emulator, EmulatorConfig, PtyPort
from robot_io.plants import make_plant, parse_serial_spec
from robot_io.pybullet_plant import PlantConfig, PybulletPlant
from robot_io.robot_model import JOINT_NAMES
from robot_io.serial_plant import DeviceError, SerialLinkError, SerialPlant
from robot_io.serial_protocol import MsgType, Status

KNEE = JOINT_NAMES.index("L_knee")
# Where timing is not the subject, generous limits: this 2-core box runs other jobs, and a
# thread can be descheduled for tens of ms. The watchdog stays armed in every test.
CALM = EmulatorConfig(watchdog_ms=1000)
LIMITS = get_preset(DEVICE_PRESET)
REPLY_TIMEOUT = 2.0


def _pty_fds() -> set[tuple[int, str]]:
    out = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(("/dev/pts/", "/dev/ptmx")):
            out.add((int(fd), target))
    return out


def _children() -> list[int]:
    me, out = os.getpid(), []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == me and fields[0] != "Z":
                out.append(int(entry.name))
    return out


@pytest.fixture(autouse=True)
def no_leaks():
    threads, fds, kids = set(threading.enumerate()), _pty_fds(), set(_children())
    yield
    deadline = time.monotonic() + 2.0
    while set(threading.enumerate()) - threads and time.monotonic() < deadline:
        time.sleep(0.01)
    assert set(threading.enumerate()) <= threads, "a thread was left running"
    assert _pty_fds() <= fds, "a pty descriptor was left open"
    assert set(_children()) <= kids, "a child process was left running"


def f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).astype(np.float64)


# ----------------------------------------------------------------------------- episodes


def _pybullet_run(seed: int, traj, rounded: bool, platform_f32: bool = False):
    """The in-process plant; `rounded`: fed exactly what the device receives (float32)."""
    ref = PybulletPlant(PlantConfig())
    try:
        q = f32(ref.nominal_posture) if rounded else ref.nominal_posture
        p = f32 if platform_f32 else (lambda x: x)
        out = [ref.reset(episode_rngs(seed)["sensors"], platform_pose=p(traj.pose[0]), posture=q)]
        for k in range(len(traj) - 1):
            if ref.failed:
                break
            push = None if platform_f32 else traj.push[k]
            j = k + 1
            out.append(ref.step(q, None, p(traj.pose[j]), p(traj.vel[j]), p(traj.acc[j]), push))
        return out, ref.truth
    finally:
        ref.close()


def _serial_episode(plant: SerialPlant, seed: int, traj) -> list:
    out = [plant.reset(episode_rngs(seed)["sensors"], platform_pose=traj.pose[0])]
    for k in range(len(traj) - 1):
        if plant.failed:
            break
        j = k + 1
        out.append(
            plant.step(
                plant.nominal_posture, None, traj.pose[j], traj.vel[j], traj.acc[j], traj.push[k]
            )
        )
    return out


def _assert_float32_exact(serial: list, ref: list) -> None:
    assert [r.tick for r in serial] == [r.tick for r in ref]
    assert [r.sim_time for r in serial] == [r.sim_time for r in ref]
    stack = lambda rs, name: np.array([getattr(r, name) for r in rs])  # noqa: E731
    # Encoders travel as integer counts: identical. Everything else is float32 on the wire:
    # identical to the float32 rounding of the in-process values, bit for bit.
    assert np.array_equal(stack(serial, "joint_pos"), stack(ref, "joint_pos"))
    for name in ("gyro", "accel", "ft"):
        assert np.array_equal(stack(serial, name), f32(stack(ref, name))), name


@pytest.mark.parametrize("seed", [0, 1])  # seed 0 stands, seed 1 falls at 2.42 s
def test_episode_over_serial_matches_pybullet(seed):
    duration = 3.0
    traj = generate_motion("platform-2dof", episode_rngs(seed)["platform"], duration, 0.005)
    plain, plain_truth = _pybullet_run(seed, traj, rounded=False)
    ref, _ = _pybullet_run(seed, traj, rounded=True)
    with Emulator(CALM, platform_motion=traj, platform_limits=LIMITS) as emu:
        with SerialPlant(emu.robot_port, reply_timeout=REPLY_TIMEOUT) as plant:
            assert plant.truth is None
            serial = _serial_episode(plant, seed, traj)
            counters = plant.device_counters()
            success, failure_time = not plant.failed, plant.failure_time
            reason = plant.failure_reason
    assert success == (not plain_truth.failed) == (seed == 0)
    if not success:
        assert failure_time == pytest.approx(plain_truth.failure_time, abs=0.011)
        assert reason == plain_truth.failure_reason
    _assert_float32_exact(serial, ref)
    # Against the float64 in-process run the encoders differ by at most a count or two.
    n = min(len(serial), len(plain))
    enc = np.array([r.joint_pos for r in serial[:n]])
    assert np.abs(enc - np.array([r.joint_pos for r in plain[:n]])).max() < 1e-4
    errors = {k: v for k, v in counters.items() if k != "frames" and v}
    assert errors == {}


def test_host_driven_platform_episode_is_exact_too():
    seed, duration = 0, 2.0
    traj = generate_motion("platform-2dof", episode_rngs(seed)["platform"], duration, 0.005)
    ref, _ = _pybullet_run(seed, traj, rounded=True, platform_f32=True)
    config = EmulatorConfig(watchdog_ms=1000, serve_platform=True)
    with Emulator(config, platform_limits=LIMITS) as emu:
        assert emu.platform_port is not None
        with SerialPlant(
            emu.robot_port,
            platform_port=emu.platform_port,
            platform_limits=LIMITS,
            reply_timeout=REPLY_TIMEOUT,
        ) as plant:
            serial = [plant.reset(episode_rngs(seed)["sensors"], platform_pose=traj.pose[0])]
            for k in range(len(traj) - 1):
                j = k + 1
                serial.append(
                    plant.step(plant.nominal_posture, None, traj.pose[j], traj.vel[j], traj.acc[j])
                )
            now = plant.platform.target(traj.pose[-1], np.zeros(6), np.zeros(6))
            assert plant.clamp_report() == {}
    assert np.array_equal(now.angle, f32(traj.pose[-1, 3:5]))  # where the last tick left it
    _assert_float32_exact(serial, ref)


# ----------------------------------------------------------------------------- safety


@pytest.fixture
def emulator(request):
    watchdog_ms = getattr(request, "param", CALM.watchdog_ms)
    config = EmulatorConfig(watchdog_ms=watchdog_ms, sensor_noise=False)
    with Emulator(config, platform_limits=LIMITS) as emu:
        yield emu


@pytest.fixture
def plant(emulator):
    with SerialPlant(emulator.robot_port, reply_timeout=REPLY_TIMEOUT) as p:
        p.reset(0)
        yield p


def _bent(plant: SerialPlant, knee: float = 0.4) -> np.ndarray:
    q = plant.nominal_posture.copy()
    q[KNEE] += knee
    return q


def _hold_ticks(plant: SerialPlant, target: np.ndarray, n: int) -> np.ndarray:
    knees = []
    for _ in range(n):
        reading, status = plant.command(target)
        assert Status.REFUSED in status
        knees.append(reading.joint_pos[KNEE])
    return np.array(knees)


@pytest.mark.parametrize("emulator", [50], indirect=True)
def test_watchdog_holds_posture_after_the_silence(plant, emulator):
    z = np.zeros(6)
    plant.step(plant.nominal_posture, None, z, z, z)  # the first command arms the watchdog
    time.sleep(0.15)  # three times the 50 ms watchdog
    with pytest.raises(DeviceError, match="watchdog tripped .*50 ms.*holding posture") as err:
        plant.step(_bent(plant), None, z, z, z)
    assert Status.WATCHDOG in err.value.status and Status.REFUSED in err.value.status
    assert plant.link.counters["events"] == 1  # the device told us as soon as it tripped
    knees = _hold_ticks(plant, _bent(plant), 40)
    assert np.abs(knees - plant.nominal_posture[KNEE]).max() < 0.01
    counters = plant.device_counters()
    assert counters["watchdog_trips"] == 1 and counters["refused"] == 41
    assert Status.ENABLED in plant.enable()
    reading, status = plant.command(_bent(plant))
    assert Status.REFUSED not in status  # follows again (not stepped on: 50 ms is tight here)


@pytest.mark.parametrize("emulator", [200], indirect=True)
def test_watchdog_stays_quiet_while_commands_flow(plant):
    z = np.zeros(6)
    for _ in range(100):
        plant.step(plant.nominal_posture, None, z, z, z)
    assert plant.device_counters()["watchdog_trips"] == 0


def test_emergency_stop_holds_and_refuses_until_enabled(plant):
    z = np.zeros(6)
    plant.step(plant.nominal_posture, None, z, z, z)
    assert Status.ESTOP in plant.estop()
    with pytest.raises(DeviceError, match="emergency stop"):
        plant.step(_bent(plant), None, z, z, z)
    knees = _hold_ticks(plant, _bent(plant), 30)
    assert np.abs(knees - plant.nominal_posture[KNEE]).max() < 0.01
    with pytest.raises(DeviceError, match="emergency stop"):
        plant.reset(0)  # a reset does not clear an e-stop either
    status = plant.enable()
    assert Status.ENABLED in status and Status.ESTOP not in status
    for _ in range(40):
        reading = plant.step(_bent(plant), None, z, z, z)
    assert reading.joint_pos[KNEE] - plant.nominal_posture[KNEE] > 0.2


def test_disable_holds_posture(plant):
    assert Status.ENABLED not in plant.disable()
    knees = _hold_ticks(plant, _bent(plant), 20)
    assert np.abs(knees - plant.nominal_posture[KNEE]).max() < 0.01


def test_out_of_limit_commands_are_clamped_on_the_host_and_reported(plant, caplog):
    z = np.zeros(6)
    lower, upper = plant.params.lower, plant.params.upper
    q = plant.nominal_posture.copy()
    q[KNEE] = upper[KNEE] + 2.0
    q[0] = lower[0] - 1.0
    vel = np.zeros(12)
    vel[3] = 100.0
    with caplog.at_level(logging.WARNING, logger="robot_io.serial_plant"):
        for _ in range(60):
            reading = plant.step(q, vel, z, z, z)
    assert plant.clamp_report() == {
        "position": {"L_hip_yaw": 60, "L_knee": 60},
        "velocity": {"L_knee": 60},
    }
    assert plant.clamped == 180
    warnings = [r.getMessage() for r in caplog.records if "clamped" in r.getMessage()]
    assert len(warnings) == 3  # once per joint and quantity, not once per tick
    assert any("L_knee position" in w for w in warnings)
    # The device got the clamped command: it never had to clamp, and the knee stays in range.
    assert plant.device_counters()["clamped"] == 0 and plant.device_clamps == 0
    assert reading.joint_pos[KNEE] <= upper[KNEE] + 0.01
    with pytest.raises(ValueError, match="12 finite"):
        plant.step(np.full(12, np.nan), None, z, z, z)


def test_device_clamps_and_refuses_what_a_faulty_host_sends(plant):
    q = plant.nominal_posture.copy()
    q[KNEE] = 10.0
    payload = sp.pack(MsgType.JOINT_CMD, pos=q, vel=np.zeros(12))
    frame = plant.link.request(MsgType.JOINT_CMD, payload, (MsgType.TELEMETRY,))
    assert Status.CLAMPED in frame.reply_head()[1]
    payload = sp.pack(MsgType.JOINT_CMD, pos=np.full(12, np.nan), vel=np.zeros(12))
    frame = plant.link.request(MsgType.JOINT_CMD, payload, (MsgType.TELEMETRY,))
    assert Status.REFUSED in frame.reply_head()[1]
    counters = plant.device_counters()
    assert (counters["clamped"], counters["bad_payload"], counters["refused"]) == (1, 1, 1)


def test_device_fault_ends_the_run_and_latches(plant, emulator, monkeypatch):
    z = np.zeros(6)
    plant.step(plant.nominal_posture, None, z, z, z)

    def broken(*args, **kwargs):
        raise RuntimeError("servo amplifier fault")

    monkeypatch.setattr(emulator.plant, "step", broken)
    with pytest.raises(DeviceError, match="device fault") as err:
        plant.step(plant.nominal_posture, None, z, z, z)
    assert Status.FAULT in err.value.status and plant.failed
    with pytest.raises(DeviceError, match="device fault"):
        plant.reset(0)
    monkeypatch.undo()
    assert Status.FAULT not in plant.enable()
    assert plant.reset(0).tick == 0 and not plant.failed


# ----------------------------------------------------------------------------- disconnects


def test_device_closing_ends_the_host_run_with_a_clear_message(plant, emulator):
    z = np.zeros(6)
    plant.step(plant.nominal_posture, None, z, z, z)
    emulator.stop()  # the device side goes away; its ptys close
    start = time.monotonic()
    with pytest.raises(SerialLinkError, match=f"serial link to {emulator.robot_port} lost"):
        plant.step(plant.nominal_posture, None, z, z, z)
    assert time.monotonic() - start < 1.0
    with pytest.raises(SerialLinkError, match="closed"):
        plant.step(plant.nominal_posture, None, z, z, z)


def test_host_closing_ends_the_emulator(emulator):
    plant = SerialPlant(emulator.robot_port)
    plant.reset(0)
    plant.close()
    assert emulator.join(timeout=2.0)
    assert emulator.stop_reason == f"host disconnected from {emulator.robot_port}"


def test_second_host_is_refused_and_missing_port_is_clear(plant, emulator):
    with pytest.raises(SerialLinkError, match="cannot open serial port"):
        SerialPlant(emulator.robot_port)
    with pytest.raises(SerialLinkError, match="cannot open serial port /dev/nonexistent-tty"):
        SerialPlant("/dev/nonexistent-tty")


def test_a_platform_port_needs_the_limits_passed_in():
    with pytest.raises(ValueError, match="platform's limits"):
        SerialPlant("/dev/nonexistent-tty", platform_port="/dev/nonexistent-tty2")


class FakeDevice:
    """A scripted device on a pty: answers HELLO and RESET, then replies per `on_command`."""

    def __init__(self, on_command) -> None:
        self.port = PtyPort("fake")
        self.on_command = on_command
        self.tick = 0
        self._stop_r, self._stop_w = os.pipe()
        self.thread = threading.Thread(target=self._serve, name="fake-device", daemon=True)
        self.thread.start()

    def telemetry(self, ack: int, tick: int, seq: int | None = None) -> bytes:
        payload = sp.pack(MsgType.TELEMETRY, ack_seq=ack, status=int(Status.ENABLED), tick=tick)
        if seq is None:
            seq, self.port._out = self.port._out, self.port._out + 1
        return sp.encode_frame(MsgType.TELEMETRY, seq, payload)

    def write(self, data: bytes) -> None:
        os.write(self.port.master, data)

    def _serve(self) -> None:
        try:
            while True:
                ready, _, _ = select.select([self.port.master, self._stop_r], [], [], 1.0)
                if self._stop_r in ready:
                    return
                if not ready:
                    continue
                for frame in self.port.read_frames():
                    self._answer(frame)
        except Exception:  # noqa: BLE001 - host gone: the thread just ends
            return

    def _answer(self, frame: sp.Frame) -> None:
        if frame.type == MsgType.HELLO:
            self.port.accept(frame)
            self.port.send(
                MsgType.INFO,
                sp.pack(
                    MsgType.INFO,
                    ack_seq=frame.seq,
                    version=sp.PROTOCOL_VERSION,
                    device=int(sp.Device.ROBOT),
                    n_axes=12,
                    period_us=sp.CONTROL_PERIOD_US,
                    watchdog_ms=50,
                    encoder_lsb=1e-5,
                ),
            )
        elif frame.type == MsgType.RESET:
            self.write(self.telemetry(frame.seq, 0))
        elif frame.type == MsgType.JOINT_CMD:
            self.tick += 1
            self.on_command(self, frame)
        elif frame.type in (MsgType.DISABLE, MsgType.ENABLE):
            self.port.send(MsgType.STATUS, sp.pack(MsgType.STATUS, ack_seq=frame.seq))

    def close(self) -> None:
        os.write(self._stop_w, b"x")
        self.thread.join(2.0)
        self.port.close()
        os.close(self._stop_r)
        os.close(self._stop_w)


def test_mute_device_times_out_with_a_clear_message():
    dev = FakeDevice(lambda d, f: None)  # never answers a joint command
    try:
        with SerialPlant(dev.port.path, reply_timeout=0.1) as plant:
            plant.reset(0)
            z = np.zeros(6)
            start = time.monotonic()
            with pytest.raises(SerialLinkError, match="no reply to joint command within 100 ms"):
                plant.step(plant.nominal_posture, None, z, z, z)
            assert time.monotonic() - start < 0.5
    finally:
        dev.close()


# ----------------------------------------------------------------------------- fuzzing


def _corrupted(rng: np.random.Generator, frame: bytes, kind: str) -> bytes:
    b = bytearray(frame)
    if kind == "truncated":
        return bytes(b[: int(rng.integers(sp.HEADER_SIZE, len(b) - 1))])
    if kind == "bad_crc":
        b[-1 - int(rng.integers(4))] ^= int(rng.integers(1, 256))
    elif kind == "flipped":
        for i in rng.choice((len(b) - sp.HEADER_SIZE - 4) * 8, size=3, replace=False):
            b[sp.HEADER_SIZE + i // 8] ^= 1 << (i % 8)
    elif kind == "bad_length":
        struct.pack_into("<H", b, 2, len(b) - sp.OVERHEAD + 1)
    elif kind == "unknown_type":
        b[4] = 0x55
    return bytes(b)


@pytest.mark.parametrize("seed", [0, 1])
def test_fuzzing_the_device_acts_on_nothing_and_counts_everything(plant, emulator, seed):
    rng = np.random.default_rng(seed)
    z = np.zeros(6)
    for _ in range(5):
        plant.step(plant.nominal_posture, None, z, z, z)
    tick, before = emulator.tick, plant.device_counters()
    wild = plant.nominal_posture + rng.uniform(-0.3, 0.3, 12)
    cmd = sp.pack(MsgType.JOINT_CMD, pos=wild, vel=np.zeros(12))
    nxt = plant.link._seq_out  # the next sequence number the host will use
    n = 15
    bursts = {"junk": rng.bytes(20_000).replace(sp.SYNC, b"\x00\x00")}
    for kind in ("truncated", "bad_crc", "flipped", "bad_length", "unknown_type"):
        bursts[kind] = b"".join(
            _corrupted(rng, sp.encode_frame(MsgType.JOINT_CMD, nxt + i, cmd), kind)
            for i in range(n)
        )
    last = (nxt - 1) % sp.SEQ_MOD  # valid frames the device has already seen, or older
    bursts["duplicate_seq"] = sp.encode_frame(MsgType.JOINT_CMD, last, cmd) * n
    bursts["out_of_order"] = b"".join(
        sp.encode_frame(t, (last - 1 - i) % sp.SEQ_MOD, p)
        for i, (t, p) in enumerate([(MsgType.JOINT_CMD, cmd), (MsgType.ESTOP, b"")] * 8)
    )
    bursts["unexpected"] = sp.encode_frame(MsgType.TELEMETRY, nxt, bytes(132)) * n
    order = list(bursts)
    rng.shuffle(order)
    for kind in order:
        data = bursts[kind]
        for pos in range(0, len(data), 997):  # odd-sized chunks, as a UART delivers them
            plant.link._ser.write(data[pos : pos + 997])
    after = plant.device_counters()  # answered after everything above was read
    delta = {k: after[k] - before[k] for k in after}
    # CRC-valid frames: the repeats, the stale ones, the misplaced TELEMETRY, and our STATS_REQ.
    assert delta["frames"] == n + 16 + n + 1
    assert delta["junk_bytes"] >= len(bursts["junk"]) - 1
    for kind in ("truncated", "bad_length", "unknown_type", "duplicate_seq", "unexpected"):
        assert delta[kind] == n, (kind, delta)
    assert delta["bad_crc"] == 2 * n  # wrong CRC and flipped payload bits
    assert delta["out_of_order"] == 16
    assert delta["refused"] == 0 and delta["bad_payload"] == 0
    assert emulator.tick == tick  # nothing moved the simulation
    assert plant.link.counters["stale_replies"] == 0  # and the device answered none of it
    reading = plant.step(plant.nominal_posture, None, z, z, z)  # the link is still in step
    assert reading.tick == tick + 1 and Status.ESTOP not in plant.status
    assert np.abs(reading.joint_pos - plant.nominal_posture).max() < 0.01


def test_fuzzing_the_host_drops_everything_but_the_real_reply():
    rng = np.random.default_rng(5)

    def noisy(dev: FakeDevice, frame: sp.Frame) -> None:
        real_seq = dev.port._out + 2
        junk = rng.bytes(int(rng.integers(10, 500))).replace(sp.SYNC, b"\x00\x00")
        stale = dev.telemetry(frame.seq, 9999, seq=real_seq - 5)  # out of order
        other = dev.telemetry((frame.seq - 1) % sp.SEQ_MOD, 7777)  # answers an old command
        dup = dev.telemetry(frame.seq, 8888, seq=dev.port._out - 1)  # repeats that seq
        real = dev.telemetry(frame.seq, 1000 + dev.tick)
        cut = _corrupted(rng, dev.telemetry(frame.seq, 5555, seq=real_seq + 100), "truncated")
        bad = _corrupted(rng, dev.telemetry(frame.seq, 6666, seq=real_seq + 100), "flipped")
        dev.write(junk + stale + cut + other + dup + bad + real)

    dev = FakeDevice(noisy)
    try:
        with SerialPlant(dev.port.path) as plant:
            plant.reset(0)
            z = np.zeros(6)
            ticks = [plant.step(plant.nominal_posture, None, z, z, z).tick for _ in range(30)]
            c = plant.link.counters
    finally:
        dev.close()
    assert ticks == [1000 + k for k in range(1, 31)]
    assert c["out_of_order"] == 30 and c["stale_replies"] == 30 and c["duplicate_seq"] == 30
    assert c["truncated"] == 30 and c["bad_crc"] == 30 and c["junk_bytes"] > 0


# ----------------------------------------------------------------------------- factory, CLI


def test_make_plant_switches_between_simulation_and_serial(emulator):
    sim = make_plant("pybullet")
    try:
        assert isinstance(sim, PybulletPlant)
    finally:
        sim.close()
    with make_plant(f"serial:{emulator.robot_port}?timeout=0.5") as plant:
        assert isinstance(plant, SerialPlant) and plant.config.reply_timeout == 0.5
        assert plant.reset(0).tick == 0
    assert parse_serial_spec("serial:/dev/ttyUSB0?platform=/dev/ttyUSB1&baudrate=2000000") == (
        "/dev/ttyUSB0",
        {"platform_port": "/dev/ttyUSB1", "baudrate": 2000000},
    )
    for bad in ("gazebo", "serial:", "serial:/dev/x?speed=1", "serial:/dev/x?timeout=soon"):
        with pytest.raises(ValueError):
            make_plant(bad)


def test_gss_emulate_keeps_serving_after_a_host_disconnects():
    proc = subprocess.Popen(
        [sys.executable, "-m", "gss.cli", "emulate", "--no-noise", "--preset", "platform-2dof"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = None
        deadline = time.monotonic() + 30
        while port is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("robot port"):
                port = line.split()[2]
        assert port is not None, proc.stderr.read()
        z = np.zeros(6)
        for host in range(2):  # the second host finds the same port served
            with SerialPlant(port) as plant:
                plant.reset(3)
                for _ in range(50):
                    reading = plant.step(plant.nominal_posture, None, z, z, z)
                assert reading.tick == 50 and not plant.failed, host
            line = proc.stdout.readline()
            while line and not line.startswith("host disconnected"):
                line = proc.stdout.readline()
            assert line.startswith(f"host disconnected from {port}"), "output ended"
            assert proc.poll() is None, "the emulator quit after a host left"
        os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "emulator stopped" in out
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        for stream in (proc.stdout, proc.stderr):
            stream.close()


def test_gss_emulate_rejects_bad_options(capsys):
    assert main(["emulate", "--platform", "--preset", "sim-tilt"]) == 2
    assert "with --platform the host does" in capsys.readouterr().err
    assert main(["emulate", "--watchdog-ms", "-1"]) == 2
    assert main(["emulate", "--preset", "nope"]) == 2
    assert "unknown platform preset" in capsys.readouterr().err
