"""One call to get a plant: the pybullet simulation or the robot behind a serial port.

Why: the launcher, the episode runner and the benchmarks switch between simulation and hardware
with a string (`--plant pybullet`, `--plant serial:/dev/ttyUSB0`), and everything downstream only
sees the `Plant` interface.

Spec grammar::

    pybullet
    serial:PORT[?platform=PORT2][&baudrate=N][&timeout=S][&reset_timeout=S]

`platform=` attaches the 2-DOF platform's own port: the platform states handed to `step()` are
then sent to it as angle targets (otherwise they are ignored; the platform runs its own program).
`timeout` is the per-tick reply timeout in seconds.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Protocol, runtime_checkable
from urllib.parse import parse_qsl

import numpy as np

from robot_io.plant_types import GroundTruth, SensorReading
from robot_io.robot_model import CONTROL_DT, RobotParams

if TYPE_CHECKING:  # the simulation and the serial link are loaded only by the plant they make
    from robot_io.pybullet_plant import PlantConfig
    from robot_io.serial_protocol import PlatformLimits


@runtime_checkable
class Plant(Protocol):
    """What every plant offers (PybulletPlant and SerialPlant); its types: robot_io.plant_types."""

    nominal_posture: np.ndarray
    truth: GroundTruth | None  # None on hardware

    @property
    def failed(self) -> bool: ...

    def reset(
        self,
        seed: int | np.random.Generator,
        platform_pose: np.ndarray | None = None,
        posture: np.ndarray | None = None,
        stance: tuple[str, ...] | None = None,
    ) -> SensorReading: ...

    def step(
        self,
        joint_pos: np.ndarray,
        joint_vel: np.ndarray | None,
        platform_pose: np.ndarray,
        platform_vel: np.ndarray,
        platform_acc: np.ndarray,
        push: np.ndarray | None = None,
    ) -> SensorReading: ...

    def close(self) -> None: ...


_SERIAL_OPTIONS = {
    "platform": ("platform_port", str),
    "baudrate": ("baudrate", int),
    "timeout": ("reply_timeout", float),
    "reset_timeout": ("reset_timeout", float),
}


def parse_serial_spec(spec: str) -> tuple[str, dict[str, object]]:
    """`serial:PORT?opt=v&...` -> (PORT, SerialPlant keyword arguments). Raises ValueError."""
    if not spec.startswith("serial:"):
        raise ValueError(f"not a serial plant spec: {spec!r}")
    port, _, query = spec[len("serial:") :].partition("?")
    if not port:
        raise ValueError("serial plant needs a port, e.g. serial:/dev/ttyUSB0")
    kwargs: dict[str, object] = {}
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)):
        if key not in _SERIAL_OPTIONS:
            raise ValueError(
                f"unknown serial plant option {key!r}; valid: {', '.join(_SERIAL_OPTIONS)}"
            )
        name, cast = _SERIAL_OPTIONS[key]
        try:
            kwargs[name] = cast(value)
        except ValueError:
            msg = f"serial plant option {key}={value!r} is not a {cast.__name__}"
            raise ValueError(msg) from None
    return port, kwargs


def check_serial_ports(spec: str) -> None:
    """For a ``serial:`` spec, fail now if a device path it names is missing or no terminal,
    before any node starts (the plant node would only find out after its start-up)."""
    if not spec.startswith("serial:"):
        return
    port, kwargs = parse_serial_spec(spec)
    for path in (port, kwargs.get("platform_port")):
        if isinstance(path, str) and path.startswith("/"):
            _check_terminal(path, spec)


def _check_terminal(path: str, spec: str) -> None:
    """Open and close the device (no configuration, no data): missing, busy or not a tty."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise FileNotFoundError(f"no serial port {path} (run.plant {spec!r})") from None
    except OSError as err:
        raise ValueError(f"cannot open serial port {path}: {err.strerror}") from None
    try:
        terminal = os.isatty(fd)
    finally:
        os.close(fd)
    if not terminal:
        raise ValueError(f"{path} is not a serial port (not a terminal device)")


def make_plant(
    spec: str = "pybullet",
    config: PlantConfig | None = None,
    params: RobotParams | None = None,
    platform_limits: PlatformLimits | None = None,
) -> Plant:
    """The plant a spec names; `config` configures the simulation (a device configures itself).

    `platform_limits` clamp the targets sent to a serial spec's `platform=` port (needed then).

    Raises ValueError for a bad spec; a serial port that cannot be opened or a device that does
    not answer raises robot_io.serial_plant.SerialLinkError.
    """
    if spec == "pybullet":
        from robot_io.pybullet_plant import PybulletPlant

        return PybulletPlant(config, params)
    if spec.startswith("serial:"):
        port, kwargs = parse_serial_spec(spec)
        if config is not None and abs(config.control_dt - CONTROL_DT) > 1e-12:
            raise ValueError("the serial protocol runs a 5 ms control tick")
        from robot_io.serial_plant import SerialPlant  # pyserial only when a port is asked for

        return SerialPlant(port, params=params, platform_limits=platform_limits, **kwargs)
    raise ValueError(f"unknown plant {spec!r}; use 'pybullet' or 'serial:PORT'")


__all__ = ["Plant", "check_serial_ports", "make_plant", "parse_serial_spec"]
