"""One run's configuration: a TOML file of sections whose every value has a default.

The launcher writes the effective configuration (file plus command-line overrides) next to the
recording and hands that file to every node process, so all four read the same values and the
recording says exactly how it was made (docs/design.md#conventions). Errors name the offending key.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from gss.episode.spec import EpisodeSpec

MODES = ("lockstep", "realtime")
BUSES = ("zenoh", "inprocess")


@dataclass(frozen=True)
class RunOptions:
    """How it is run: transport, pacing, time-outs and where the recording goes."""

    mode: str = "lockstep"
    bus: str = "zenoh"
    plant: str = "pybullet"  # or "serial:/dev/ttyX[?platform=/dev/ttyY]" (real robot, emulator)
    out: str = ""  # "" = recordings/run-<date>-<time>
    overwrite: bool = False  # replace an episode file already in out (else refuse)
    step_timeout: float = 2.0  # s a lock-step tick may wait for its two replies
    # Real time: the plant holds the previous command when one is late, as a servo does, and
    # stops the run once commands have been late for longer than this in a row (its watchdog).
    # 0.02 s is four ticks; 0 switches the watchdog off.
    watchdog: float = 0.02
    start_timeout: float = 30.0  # s for every node to come up
    status_interval: float = 0.2  # s between status messages of the waiting nodes
    flush_interval: float = 1.0  # s between incremental writes of the recording
    # The plant and the stabilizer nodes each keep a core of their own (CPU affinity) when the
    # process may use two or more; false leaves them to the OS (several runs side by side).
    pin_cores: bool = True
    # Real time: the plant and the stabilizer run at this SCHED_FIFO priority where the OS allows
    # it (root, CAP_SYS_NICE or an rtprio limit), so nothing of normal priority delays them;
    # 0 leaves them in the normal scheduler. Lock-step runs never use it.
    rt_priority: int = 10


@dataclass(frozen=True)
class ZenohOptions:
    """Transport settings; every endpoint is on 127.0.0.1."""

    hub_port: int = 0  # the launcher's listening port; 0 = a free port
    lease: float = 1.0  # s after which a frozen peer counts as gone
    # Send each message at once (true) or let Zenoh batch what is queued (false). Measured here
    # on 2 cores: batching gave about 15 % more lock-step ticks/s, as a put costs less.
    express: bool = False


@dataclass(frozen=True)
class RunConfig:
    """The whole configuration; ``RunConfig()`` is the default run."""

    episode: EpisodeSpec = field(default_factory=EpisodeSpec)
    run: RunOptions = field(default_factory=RunOptions)
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def with_values(self, **dotted: Any) -> RunConfig:
        """A copy with ``section__key=value`` overrides (``None`` values are ignored)."""
        sections = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in dotted.items():
            if value is None:
                continue
            section, _, key = name.partition("__")
            if section not in sections or key not in _field_names(sections[section]):
                raise ValueError(f"unknown configuration key {section}.{key}")
            sections[section] = replace(sections[section], **{key: value})
        cfg = RunConfig(**sections)
        cfg.validate()
        return cfg

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return asdict(self)

    def to_toml(self) -> str:
        """TOML text that ``load_config`` reads back to an equal configuration."""
        lines: list[str] = []
        for section, values in self.as_dict().items():
            lines.append(f"[{section}]")
            lines.extend(f"{key} = {_toml_value(v)}" for key, v in values.items())
            lines.append("")
        return "\n".join(lines)

    def validate(self) -> None:
        """Check types and values; ValueError names the key."""
        for section in fields(self):
            obj = getattr(self, section.name)
            for f in fields(obj):
                _check_type(f"{section.name}.{f.name}", getattr(obj, f.name), f.type)
        ep, run, zc = self.episode, self.run, self.zenoh
        _check_positive("episode.duration", ep.duration)
        try:
            ep.validate()
        except ValueError as err:
            raise ValueError(f"episode.{err}") from None
        _check_choice("run.mode", run.mode, MODES)
        _check_choice("run.bus", run.bus, BUSES)
        if run.plant != "pybullet" and not run.plant.startswith("serial:"):
            raise ValueError(f"run.plant: {run.plant!r} is neither 'pybullet' nor 'serial:PORT'")
        for key in ("step_timeout", "start_timeout", "status_interval", "flush_interval"):
            _check_positive(f"run.{key}", getattr(run, key))
        if not (math.isfinite(run.watchdog) and run.watchdog >= 0):
            raise ValueError(f"run.watchdog must be >= 0 s (0: off), got {run.watchdog}")
        if not 0 <= run.rt_priority <= 99:
            raise ValueError(f"run.rt_priority must be 0..99 (0: none), got {run.rt_priority}")
        if not 0 <= zc.hub_port < 65536:
            raise ValueError(f"zenoh.hub_port must be 0..65535, got {zc.hub_port}")
        _check_positive("zenoh.lease", zc.lease)


def load_config(path: str | Path | None = None) -> RunConfig:
    """Read a TOML file (missing sections and keys take their defaults) and validate it."""
    if path is None:
        cfg = RunConfig()
        cfg.validate()
        return cfg
    path = Path(path)
    text = _read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML: {err}") from None
    try:
        return config_from_dict(data)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


def _read_text(path: Path) -> str:
    """The file's text; a folder, unreadable bytes or permissions give an error naming it."""
    if path.is_dir():
        raise ValueError(f"{path} is a folder; --config takes a TOML file")
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise  # the CLI's clean "No such file"
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text (byte {err.start}); TOML is UTF-8") from None
    except OSError as err:
        raise ValueError(f"{path}: cannot read the config file ({err.strerror})") from None


def config_from_dict(data: dict[str, Any]) -> RunConfig:
    """Build a configuration from parsed TOML; unknown sections or keys are errors."""
    defaults = RunConfig()
    sections = {f.name: getattr(defaults, f.name) for f in fields(defaults)}
    for section, values in data.items():
        if section not in sections:
            raise ValueError(f"unknown section [{section}] (known: {', '.join(sections)})")
        if not isinstance(values, dict):
            raise ValueError(f"{section} must be a [{section}] table")
        known = _field_names(sections[section])
        for key in values:
            if key not in known:
                raise ValueError(f"unknown key {section}.{key} (known: {', '.join(sorted(known))})")
        sections[section] = replace(sections[section], **values)
    cfg = RunConfig(**sections)
    cfg.validate()
    return cfg


def _field_names(obj: object) -> set[str]:
    return {f.name for f in fields(obj)}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    return json.dumps(str(v))  # JSON string escapes are valid TOML basic-string escapes


_TYPES = {"float": (int, float), "int": (int,), "str": (str,), "bool": (bool,)}


def _check_type(key: str, value: Any, type_name: Any) -> None:
    name = type_name if isinstance(type_name, str) else type_name.__name__
    ok = isinstance(value, _TYPES[name]) and (name == "bool" or not isinstance(value, bool))
    if not ok:
        raise ValueError(f"{key} must be {'a' if name != 'int' else 'an'} {name}, got {value!r}")


def _check_positive(key: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{key} must be a positive number, got {value!r}")


def _check_choice(key: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{key}: unknown value {value!r}; valid: {', '.join(choices)}")
