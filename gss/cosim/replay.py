"""Replay a recording's inputs to a stabilizer and compare its outputs with the recorded ones.

The replayer stands in for the plant and the platform: for each recorded tick k it publishes
platform(k) and sensors(k) exactly as recorded (same values, tick and time) and waits for
command(k) (lock-step), or paces the ticks at 200 Hz and takes what arrives (real time). The
stabilizer is a `StabilizerNode` on the same in-process bus, one in this process on a Zenoh
session, or an external ``gss node stabilizer`` that connects to the printed endpoint (the
replayer holds the ``plant`` liveliness token, so the node treats it as the plant).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gss.catalog import CONTROL_DT
from gss.nodes import FINAL_KEY
from gss.recording.rrd_reader import RecordingError, read_raw, streams
from gss.recording.streams import Stream
from gss.run_config import RunConfig, config_from_dict
from gss.schema import COMMAND, PLATFORM, SENSORS, STABILIZER, STATUS, Message, encode
from gss.transport.bus import Bus, TypedSubscriber

RESEND_S = 0.1  # s between repeats of tick 0 while routes form (as the plant does)


@dataclass
class ReplayResult:
    """How the replayed stabilizer's outputs compare with the recording's."""

    recording: Path
    controller: str
    ticks: int  # ticks replayed
    compared: int  # ticks with both a recorded and a replayed command
    missing: int  # replayed ticks without a command in time
    max_diff: dict[str, float] = field(default_factory=dict)  # per field, max |replayed − rec|
    first_diff_tick: int | None = None
    wall_s: float = 0.0

    @property
    def max_abs(self) -> float:
        cmd = [v for k, v in self.max_diff.items() if k.startswith(COMMAND.key)]
        return max(cmd) if cmd else float("nan")

    @property
    def identical(self) -> bool:
        return self.compared > 0 and self.max_abs == 0.0 and self.missing == 0


def replay_config(props: dict[str, Any], controller: str | None = None) -> RunConfig:
    """The episode configuration of a recording (recorder: its config; run_episode: its spec)."""
    if isinstance(props.get("config"), dict):
        cfg = config_from_dict(
            {k: v for k, v in props["config"].items() if k in ("episode", "run", "zenoh")}
        )
    else:
        impact = props.get("impact") or "none"
        cfg = RunConfig().with_values(
            episode__controller=props.get("controller"),
            episode__motion=props.get("motion"),
            episode__preset=props.get("preset"),
            episode__seed=props.get("seed"),
            episode__duration=_float(props.get("duration")),
            episode__impact=impact,
            episode__sensor_noise=props.get("sensor_noise"),
            episode__stop_on_failure=props.get("stop_on_failure"),
        )
    return cfg.with_values(episode__controller=controller)


def _float(v: Any) -> float | None:
    return None if v is None else float(v)


def _rows(stream: Stream) -> dict[int, tuple[float, np.ndarray]]:
    return {
        int(t): (float(s), d)
        for t, s, d in zip(stream.ticks, stream.sim_time, stream.data, strict=True)
    }


def _fill_platform(path: Path, stream: Stream, cfg: RunConfig) -> None:
    """Fields a file lacks (run_episode records no platform acceleration) from the seeded
    trajectory the platform node would publish, after checking it matches the recorded pose."""
    missing = np.isnan(stream.data).all(axis=0)
    if not missing.any():
        return
    from gss.nodes.platform_node import make_trajectory, platform_rows

    rows = platform_rows(make_trajectory(cfg))
    ticks = stream.ticks.astype(np.int64)
    if ticks.max() >= len(rows):
        raise RecordingError(f"{path}: platform ticks beyond the seeded trajectory")
    pose = PLATFORM.slices["pose"]
    if not np.array_equal(rows[ticks, pose], stream.data[:, pose]):
        raise RecordingError(
            f"{path}: lacks platform fields and its poses are not the seeded "
            "trajectory's, so they cannot be rebuilt"
        )
    stream.data[:, missing] = rows[ticks][:, missing]


class _Collector:
    """The commands (and stabilizer records) coming back, by tick."""

    def __init__(self, bus: Bus) -> None:
        self.commands: dict[int, np.ndarray] = {}
        self.records: dict[int, np.ndarray] = {}
        self._cv = threading.Condition()
        self._subs = [
            TypedSubscriber(bus, COMMAND, self._on_command, name="replay"),
            TypedSubscriber(bus, STABILIZER, self._on_record, name="replay"),
        ]

    def _on_command(self, msg: Message) -> None:
        with self._cv:
            self.commands.setdefault(msg.tick, np.array(msg.data))
            self._cv.notify_all()

    def _on_record(self, msg: Message) -> None:
        with self._cv:
            self.records.setdefault(msg.tick, np.array(msg.data))

    def wait(self, tick: int, timeout: float) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: tick in self.commands, timeout)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def replay(
    path: str | Path,
    *,
    controller: str | None = None,
    bus: str = "inprocess",
    realtime: bool = False,
    port: int | None = None,
    external: bool = False,
    timeout: float = 2.0,
    on_endpoint: Callable[[str, RunConfig], None] | None = None,
) -> ReplayResult:
    """Replay ``path``'s platform and sensor streams to a stabilizer; see the module doc."""
    path = Path(path)
    raw = read_raw(path)
    rec = streams(raw)
    for key in (SENSORS.key, PLATFORM.key):
        if key not in rec:
            raise RecordingError(f"{path}: no {key} messages to replay")
    cfg = replay_config(raw.properties, controller)
    cfg = replace(cfg, run=replace(cfg.run, bus=bus, mode="realtime" if realtime else "lockstep"))
    _fill_platform(path, rec[PLATFORM.key], cfg)
    sensors, platform = _rows(rec[SENSORS.key]), _rows(rec[PLATFORM.key])
    ticks = sorted(t for t in sensors if t in platform)
    if not ticks:
        raise RecordingError(f"{path}: no tick has both sensors and a platform state")
    t0 = time.monotonic()
    with _Session(cfg, bus, port, external, on_endpoint) as session:
        got = _Collector(session.bus)
        try:
            session.start_stabilizer()
            missing = _drive(session.bus, got, ticks, sensors, platform, realtime, timeout)
        finally:
            session.bus.publish_msg(
                STATUS, ticks[-1], ticks[-1] * CONTROL_DT, STATUS.zeros(), key=FINAL_KEY
            )
            got.close()
    result = _compare(path, cfg.episode.controller, rec, got, len(ticks), missing)
    result.wall_s = time.monotonic() - t0
    return result


def _drive(
    bus: Bus,
    got: _Collector,
    ticks: list[int],
    sensors: dict,
    platform: dict,
    realtime: bool,
    timeout: float,
) -> int:
    """Publish platform(k) and sensors(k) for every tick; returns how many got no command."""
    missing = 0
    start = time.monotonic()
    for i, k in enumerate(ticks):
        p_time, p_row = platform[k]
        s_time, s_row = sensors[k]
        payloads = (encode(PLATFORM, k, p_time, p_row), encode(SENSORS, k, s_time, s_row))
        if realtime:
            delay = start + i * CONTROL_DT - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            bus.publish(PLATFORM.key, payloads[0])
            bus.publish(SENSORS.key, payloads[1])
            continue
        deadline = time.monotonic() + (timeout * 15 if i == 0 else timeout)
        while True:  # tick 0 is repeated until the routes carry it (docs/design.md#transport)
            bus.publish(PLATFORM.key, payloads[0])
            bus.publish(SENSORS.key, payloads[1])
            if not bus.threaded or got.wait(k, RESEND_S if i == 0 else timeout):
                break
            if time.monotonic() >= deadline:
                break
        if k not in got.commands:
            missing += 1
            if not bus.threaded:
                break  # nothing can arrive later on the synchronous bus
    if realtime:  # the last answers may still be on their way
        if bus.threaded:
            got.wait(ticks[-1], timeout)
        missing = sum(1 for k in ticks if k not in got.commands)
    return missing


def _compare(
    path: Path, controller: str, rec: dict[str, Stream], got: _Collector, n: int, missing: int
) -> ReplayResult:
    result = ReplayResult(path, controller, n, 0, missing)
    commanded = set(_rows(rec[COMMAND.key])) if COMMAND.key in rec else set()
    for spec, replayed in ((COMMAND, got.commands), (STABILIZER, got.records)):
        recorded = rec.get(spec.key)
        if recorded is None or not replayed:
            continue
        rows = _rows(recorded)
        # Only ticks that had a command: a run_episode computes none at its last tick.
        both = sorted(set(rows) & set(replayed) & commanded)
        if not both:
            continue
        a = np.stack([replayed[k] for k in both])
        b = np.stack([rows[k][1] for k in both])
        diff = np.abs(a - b)
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        diff[same] = 0.0
        for name, sl in spec.slices.items():
            result.max_diff[f"{spec.key}/{name}"] = float(np.nanmax(diff[:, sl], initial=0.0))
        if spec is COMMAND:
            result.compared = len(both)
            bad = np.flatnonzero(~same.all(axis=1))
            result.first_diff_tick = int(both[bad[0]]) if bad.size else None
    return result


class _Session:
    """The bus the replayer publishes on and the stabilizer it answers to."""

    def __init__(
        self,
        cfg: RunConfig,
        bus: str,
        port: int | None,
        external: bool,
        on_endpoint: Callable[[str, RunConfig], None] | None,
    ) -> None:
        self.cfg, self.kind, self.external = cfg, bus, external
        self.on_endpoint = on_endpoint
        self._closers: list[Callable[[], None]] = []
        self.node = None
        if bus == "inprocess":
            if external:
                raise ValueError("an external stabilizer needs --bus zenoh")
            from gss.transport.inprocess import InProcessBus

            self.bus: Bus = InProcessBus()
        elif bus == "zenoh":
            from gss.transport.zenoh_bus import ZenohBus, free_ports, loopback_endpoint

            self.endpoint = loopback_endpoint(port or free_ports(1)[0])
            self.bus = ZenohBus(listen=[self.endpoint], lease_s=cfg.zenoh.lease)
        else:
            raise ValueError(f"bus must be inprocess or zenoh, got {bus!r}")
        self._closers.append(self.bus.close)

    def __enter__(self) -> _Session:
        return self

    def start_stabilizer(self) -> None:
        from gss.nodes import Peers
        from gss.nodes.stabilizer_node import StabilizerNode

        self._closers.insert(0, self.bus.declare_liveliness("plant").undeclare)
        peers = Peers(self.bus)
        self._closers.insert(0, peers.undeclare)
        if self.external:
            if self.on_endpoint is not None:
                self.on_endpoint(self.endpoint, self.cfg)
            self._await(peers, self.cfg.run.start_timeout)
            return
        node_bus = self.bus
        if self.kind == "zenoh":
            from gss.transport.zenoh_bus import ZenohBus

            node_bus = ZenohBus(connect=[self.endpoint], lease_s=self.cfg.zenoh.lease)
            self._closers.insert(0, node_bus.close)
        self.node = StabilizerNode(node_bus, self.cfg)
        self.node.start()
        self._closers.insert(0, self.node.close)
        if self.kind == "zenoh":
            self._await(peers, self.cfg.run.start_timeout)

    @staticmethod
    def _await(peers: Any, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not peers.up("stabilizer"):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no stabilizer joined within {timeout:g} s")
            time.sleep(0.02)

    def __exit__(self, *exc: object) -> None:
        for close in self._closers:
            try:
                close()
            except Exception:  # noqa: BLE001 - closing everything matters more
                pass
