"""`gss emulate`: the robot's serial protocol on a pseudo-terminal, backed by the pybullet plant.

Why: run the whole hardware path (`--plant serial:PORT`) without the robot. It prints the device
path(s) to give the host, then serves until Ctrl-C (or SIGTERM): a host that disconnects is
reported and the same path serves the next one.
"""

from __future__ import annotations

import argparse
import signal

import numpy as np

from gss.catalog import CONTROL_DT
from platform_sim.motion import generate_motion
from platform_sim.presets import DEVICE_PRESET, get_preset

DEFAULT_PRESET = "static"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "emulate",
        help="serve the robot's serial protocol on a pseudo-terminal (no hardware needed)",
        description="Emulate the robot (and with --platform the 2-DOF platform) behind the serial "
        "protocol of docs/serial-protocol.md, on pseudo-terminals backed by the pybullet plant. "
        "Prints the device path to use as --plant serial:PATH.",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="episode seed of the device-side platform motion"
    )
    p.add_argument(
        "--preset",
        default=None,
        help=f"device-side platform motion preset (default {DEFAULT_PRESET}; not with --platform)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=600.0,
        help="length of the device-side platform motion, s (then it holds still; default 600)",
    )
    p.add_argument(
        "--watchdog-ms",
        type=float,
        default=50.0,
        help="hold posture after this command silence, ms (0 = off; default 50)",
    )
    p.add_argument("--no-noise", action="store_true", help="switch the sensor noise off")
    p.add_argument(
        "--platform",
        action="store_true",
        help="also emulate the 2-DOF platform on its own pty, driven by the host's angle targets",
    )
    p.set_defaults(func=_run)


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _report_host_gone(path: str) -> None:
    print(f"host disconnected from {path}; serving the next host", flush=True)


def _run(args: argparse.Namespace) -> int:
    from gss.episode.spec import episode_rngs
    from robot_io.emulator import Emulator, EmulatorConfig

    if args.platform and args.preset is not None:
        raise ValueError("--preset moves the platform on the device; with --platform the host does")
    if not (np.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    config = EmulatorConfig(
        watchdog_ms=args.watchdog_ms, sensor_noise=not args.no_noise, serve_platform=args.platform
    )
    motion = None
    if not args.platform:
        preset = get_preset(args.preset or DEFAULT_PRESET)
        motion = generate_motion(
            preset, episode_rngs(args.seed)["platform"], args.duration, CONTROL_DT
        )
    emu = Emulator(config, platform_motion=motion, platform_limits=get_preset(DEVICE_PRESET))
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        spec = f"serial:{emu.robot_port}"
        print(f"robot port     {emu.robot_port}", flush=True)
        if emu.platform_port is not None:
            spec += f"?platform={emu.platform_port}"
            print(f"platform port  {emu.platform_port}  (host-driven 2-DOF platform)")
        else:
            print(f"platform       device-side preset {preset.name}, seed {args.seed}")
        wd = f"{args.watchdog_ms:g} ms" if args.watchdog_ms > 0 else "off"
        print(f"watchdog       {wd}; sensor noise {'off' if args.no_noise else 'on'}")
        print(f"host           --plant '{spec}'")
        print("serving; Ctrl-C to stop", flush=True)
        try:
            reason = emu.serve(on_host_gone=_report_host_gone)
        except KeyboardInterrupt:
            reason = "stopped"
        print(f"emulator {reason}", flush=True)
    finally:
        signal.signal(signal.SIGTERM, previous)
        emu.close()
    return 0
