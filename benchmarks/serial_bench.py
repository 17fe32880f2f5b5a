"""Serial path cost: codec, round trips over a pseudo-terminal, added latency per control tick.

Run: python benchmarks/serial_bench.py [--round-trips 5000] [--ticks 1000]. Prints figures;
asserts nothing. Three measurements:

1. codec: pack + frame a JOINT_CMD, parse + decode a TELEMETRY (the per-tick protocol work).
2. round trips at the protocol's frame sizes (107-byte command, 143-byte telemetry) through
   pyserial and a pty, against a bare responder (no physics) in a child process and in a thread.
3. one control tick of the in-process PybulletPlant against the same tick through SerialPlant and
   the emulator (`gss emulate` as a child process, and the Emulator in a thread): the difference
   is what the serial path adds per tick.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import threading
import time
import tty

import numpy as np

from robot_io import serial_protocol as sp
from robot_io.serial_protocol import MsgType

BAUD_REAL = 921600  # what a USB-serial adapter to the upper computer would run


def _telemetry_payload(ack: int) -> bytes:
    return sp.pack(MsgType.TELEMETRY, ack_seq=ack, status=1, tick=ack, gyro=[0.1, 0.2, 0.3])


def respond(fd: int) -> None:
    """Bare device: INFO for HELLO, STATUS for controls, TELEMETRY for every JOINT_CMD."""
    parser, out = sp.StreamParser(), 0
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            return
        if not data:
            return
        for frame in parser.feed(data):
            if frame.type == MsgType.HELLO:
                mtype, payload = (
                    MsgType.INFO,
                    sp.pack(
                        MsgType.INFO,
                        ack_seq=frame.seq,
                        version=sp.PROTOCOL_VERSION,
                        device=int(sp.Device.ROBOT),
                        n_axes=12,
                        period_us=sp.CONTROL_PERIOD_US,
                        encoder_lsb=2.4544e-6,
                    ),
                )
            elif frame.type == MsgType.JOINT_CMD:
                mtype, payload = MsgType.TELEMETRY, _telemetry_payload(frame.seq)
            else:
                mtype, payload = MsgType.STATUS, sp.pack(MsgType.STATUS, ack_seq=frame.seq)
            os.write(fd, sp.encode_frame(mtype, out, payload))
            out = (out + 1) % sp.SEQ_MOD


def _stats(samples: list[float]) -> str:
    s = sorted(samples)
    med, p99 = statistics.median(s), s[int(0.99 * (len(s) - 1))]
    return f"median {med * 1e6:7.1f} µs   p99 {p99 * 1e6:7.1f} µs"


def _per_call(fn, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def bench_codec(n: int = 20000) -> None:
    pos, vel = np.linspace(-1, 1, 12), np.zeros(12)

    def enc() -> bytes:
        payload = sp.pack(MsgType.JOINT_CMD, pos=pos, vel=vel)
        return sp.encode_frame(MsgType.JOINT_CMD, 1, payload)

    tele = sp.encode_frame(MsgType.TELEMETRY, 1, _telemetry_payload(1))
    parser = sp.StreamParser()

    def dec() -> None:
        (frame,) = parser.feed(tele)
        rec = frame.fields()
        sp.encoder_angles(rec["encoder"], 2.4544e-6)
        rec["gyro"].astype(np.float64), rec["accel"].astype(np.float64), rec["ft"].astype(float)

    cmd_b, tele_b = sp.frame_size(MsgType.JOINT_CMD), sp.frame_size(MsgType.TELEMETRY)
    print("1. codec (per tick, host side)")
    print(f"   pack + frame JOINT_CMD ({cmd_b} B)     {_per_call(enc, n) * 1e6:6.1f} µs")
    print(f"   parse + decode TELEMETRY ({tele_b} B)  {_per_call(dec, n) * 1e6:6.1f} µs")


def _open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def _round_trips(port: str, n: int) -> list[float]:
    from robot_io.serial_plant import SerialLink

    link = SerialLink(port, sp.Device.ROBOT, reply_timeout=1.0)
    payload = sp.pack(MsgType.JOINT_CMD, pos=np.zeros(12), vel=np.zeros(12))
    try:
        for _ in range(200):  # warm up
            link.request(MsgType.JOINT_CMD, payload, (MsgType.TELEMETRY,))
        times = []
        for _ in range(n):
            t = time.perf_counter()
            link.request(MsgType.JOINT_CMD, payload, (MsgType.TELEMETRY,))
            times.append(time.perf_counter() - t)
        return times
    finally:
        link.close()


def bench_round_trips(n: int) -> None:
    print(f"2. round trips over a pty, pyserial, bare responder ({n} each)")
    master, slave, path = _open_pty()
    child = subprocess.Popen(
        [sys.executable, __file__, "--respond", str(master)], pass_fds=(master,)
    )
    os.close(master)
    try:
        times = _round_trips(path, n)
    finally:
        os.close(slave)
        child.wait(timeout=10)
    print(
        f"   responder in a child process: {1 / statistics.mean(times):7.0f} /s   {_stats(times)}"
    )
    master, slave, path = _open_pty()
    thread = threading.Thread(target=respond, args=(master,), daemon=True)
    thread.start()
    try:
        times = _round_trips(path, n)
    finally:
        os.close(slave)
        thread.join(5)
        os.close(master)
    print(
        f"   responder in a thread:        {1 / statistics.mean(times):7.0f} /s   {_stats(times)}"
    )
    wire = (sp.frame_size(MsgType.JOINT_CMD) + sp.frame_size(MsgType.TELEMETRY)) * 10 / BAUD_REAL
    print(
        f"   (a real UART at {BAUD_REAL} baud, 8N1, adds {wire * 1e3:.2f} ms of wire time per tick)"
    )


def _plant_ticks(plant, n: int) -> list[float]:
    z = np.zeros(6)
    plant.reset(0)
    times = []
    for _ in range(n):
        t = time.perf_counter()
        plant.step(plant.nominal_posture, None, z, z, z)
        times.append(time.perf_counter() - t)
    return times


def bench_ticks(n: int) -> None:
    from platform_sim.presets import DEVICE_PRESET, get_preset
    from robot_io.emulator import Emulator, EmulatorConfig
    from robot_io.pybullet_plant import PlantConfig, PybulletPlant
    from robot_io.serial_plant import SerialPlant

    print(f"3. one control tick, standing on a still platform ({n} ticks, noise on)")
    with PybulletPlant(PlantConfig()) as plant:
        local = _plant_ticks(plant, n)
    print(f"   in-process PybulletPlant.step        {_stats(local)}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "gss.cli", "emulate", "--watchdog-ms", "1000"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        port = next(line.split()[2] for line in proc.stdout if line.startswith("robot port"))
        with SerialPlant(port, reply_timeout=2.0) as plant:
            remote = _plant_ticks(plant, n)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    print(f"   SerialPlant.step, gss emulate child   {_stats(remote)}")
    emulator = Emulator(EmulatorConfig(watchdog_ms=1000), platform_limits=get_preset(DEVICE_PRESET))
    with emulator as emu, SerialPlant(emu.robot_port) as plant:
        threaded = _plant_ticks(plant, n)
    print(f"   SerialPlant.step, Emulator in thread  {_stats(threaded)}")
    med = statistics.median
    print(
        f"   added per tick (median): child process {(med(remote) - med(local)) * 1e3:.3f} ms, "
        f"thread {(med(threaded) - med(local)) * 1e3:.3f} ms; "
        f"ticks/s {1 / statistics.mean(remote):.0f} (child) vs {1 / statistics.mean(local):.0f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--round-trips", type=int, default=5000)
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--respond", type=int, help=argparse.SUPPRESS)  # child mode: the pty fd
    args = ap.parse_args()
    if args.respond is not None:
        respond(args.respond)
        return
    bench_codec()
    bench_round_trips(args.round_trips)
    bench_ticks(args.ticks)


if __name__ == "__main__":
    main()
