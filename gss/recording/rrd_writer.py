"""Write episodes as rerun `.rrd` files: schema messages in column blocks, scene, blueprint.

Each file has a `RecordingStream` of its own (never rerun's global one), so one process can
write many recordings, e.g. a batch of `run_episode`s. Rows are buffered and logged with
`send_columns` a block at a time (per-scalar `log` is ~100x slower: docs/design.md#recordings); the
sink writes each block as it comes, so a killed writer leaves every flushed block readable and
`gss.recording.repair` adds the footer. The summary also goes to ``<episode>.json`` beside it.
"""

from __future__ import annotations

import json
import logging
import os
import uuid
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from gss.catalog import CONTROL_DT
from gss.recording import layout as L
from gss.recording.blueprint import default_blueprint
from gss.recording.robot_view import Scene
from gss.recording.signals import TIME, schema_blocks
from gss.recording.viewer import reachable
from gss.schema import COMMAND, PLATFORM, SCHEMA_VERSION, SENSORS, STABILIZER, TRUTH, spec_for_key

VIEWER_ENV = L.VIEWER_ENV
log = logging.getLogger(__name__)


def package_version() -> str:
    try:
        return metadata.version("gss-toolkit")
    except metadata.PackageNotFoundError:
        return "unknown"


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Atomically (rename), so a reader never sees half a summary."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def _flat_properties(props: Mapping[str, Any]) -> dict[str, Any]:
    """The scalar entries, typed stably (the viewer shows these); the rest only in the JSON."""
    flat: dict[str, Any] = {}
    for k, v in props.items():
        if isinstance(v, bool | str):
            flat[k] = v
        elif isinstance(v, int | np.integer):
            flat[k] = int(v)
        elif isinstance(v, float | np.floating):
            flat[k] = float(v)
    return flat


class RrdWriter:
    """One recording file (plus, optionally, a live viewer) and what goes into it.

    The live viewer gets a stream of its own with the same recording id, so a viewer that is
    gone or slow can never fail or stall the file: its errors are logged and it is dropped.
    """

    def __init__(
        self, path: str | Path, name: str, viewer_url: str | None = None, scene: bool = True
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        recording_id = f"{name}-{uuid.uuid4().hex[:12]}"
        self.rec = rr.RecordingStream(L.APP_ID, recording_id=recording_id)
        self.rec.set_sinks(rr.FileSink(str(self.path)), default_blueprint=default_blueprint())
        self.live: rr.RecordingStream | None = None
        if viewer_url:
            if reachable(viewer_url):
                self.live = rr.RecordingStream(L.APP_ID, recording_id=recording_id)
                self.live.set_sinks(rr.GrpcSink(viewer_url), default_blueprint=default_blueprint())
            else:
                log.warning(
                    "no rerun viewer at %s: recording %s without live view", viewer_url, self.path
                )
        self._streams = [s for s in (self.rec, self.live) if s is not None]
        for stream in self._streams:
            stream.send_recording_name(name)
        self._named: set[str] = set()
        self._info: dict[str, dict] = {}
        self._closed = False
        self.scene = (
            Scene(self.send, log=self._log, send_chunks=self._send_chunks) if scene else None
        )
        if self.scene is not None:
            self.scene.static()

    def _each(self, call: str, *args: Any, **kwargs: Any) -> None:
        getattr(self.rec, call)(*args, **kwargs)
        if self.live is not None:
            try:
                getattr(self.live, call)(*args, **kwargs)
            except Exception as err:  # the viewer went away: keep recording the file
                log.warning("live viewer dropped: %s", err)
                self._drop_live()

    def _drop_live(self) -> None:
        live, self.live = self.live, None
        if live is not None:
            try:
                live.flush(timeout_sec=0.0)
            except Exception:  # noqa: BLE001 - already failing; nothing else to do
                pass

    def _log(self, entity: str, archetype: Any, static: bool = True) -> None:
        self._each("log", entity, archetype, static=static)

    def _send_chunks(self, chunks: list) -> None:
        self._each("send_chunks", chunks)

    def send(self, entity: str, ticks: np.ndarray, times: np.ndarray, columns: Any) -> None:
        """One block of columns on both timelines."""
        self._each(
            "send_columns",
            entity,
            indexes=[
                rr.TimeColumn(L.TICK, sequence=np.asarray(ticks, np.int64)),
                rr.TimeColumn(L.SIM_TIME, duration=np.asarray(times, np.float64)),
            ],
            columns=columns,
        )

    def fields(
        self, key: str, ticks: np.ndarray, times: np.ndarray, values: Mapping[str, np.ndarray]
    ) -> None:
        """A block of messages of ``key``: header times on the key, each field below it."""
        if len(ticks) == 0:
            return
        spec = spec_for_key(key)
        if key not in self._named:
            for name in values:
                labels = spec.fields[list(spec.slices).index(name)].labels if spec else None
                width = np.asarray(values[name]).shape[1]
                self._log(
                    L.field_entity(key, name),
                    rr.SeriesLines(names=list(labels or [str(i) for i in range(width)])),
                )
            self._named.add(key)
        self.send(key, ticks, times, rr.AnyValues.columns(**{L.HEADER: np.asarray(times)}))
        for name, block in values.items():
            self.send(
                L.field_entity(key, name),
                ticks,
                times,
                rr.Scalars.columns(scalars=np.asarray(block, np.float64)),
            )

    def messages(self, key: str, ticks: np.ndarray, times: np.ndarray, data: np.ndarray) -> None:
        """A block of whole messages (the schema's flat data rows) of ``key``."""
        spec = spec_for_key(key)
        if spec is None or data.shape[1] != spec.size:
            self.fields(key, ticks, times, {"values": data})
            return
        self.fields(key, ticks, times, {n: data[:, s] for n, s in spec.slices.items()})

    def signal(self, name: str, ticks: np.ndarray, times: np.ndarray, values: np.ndarray) -> None:
        """A run_episode signal the schema has no field for, under ``episode/<name>``; its dtype
        and per-tick shape go into the properties so the reader restores them."""
        values = np.asarray(values)
        self._info[name] = {"dtype": values.dtype.str, "shape": list(values.shape[1:])}
        flat = values.reshape(len(values), -1).astype(np.float64)
        self.fields(f"{L.EPISODE}/{name}", ticks, times, {"values": flat})

    def properties(self, props: Mapping[str, Any]) -> None:
        """Per-episode properties (static: the last one written wins)."""
        full = {**props, "package_version": package_version(), "schema_version": SCHEMA_VERSION}
        comps = _flat_properties(full)
        comps[L.SUMMARY] = json.dumps(full, default=str)
        if self._info:
            comps[L.SIGNAL_INFO] = json.dumps(self._info)
        self._each("send_property", L.PROPERTY, rr.AnyValues(**comps))

    def flush(self) -> None:
        """Everything sent so far is in the file (the live viewer is not waited for)."""
        self.rec.flush()
        if self.live is not None:
            try:
                self.live.flush(timeout_sec=0.0)
            except Exception as err:
                log.warning("live viewer dropped: %s", err)
                self._drop_live()

    def close(self) -> None:
        """Flush and close the sinks; closing the file sink writes the footer."""
        if not self._closed:
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()
            if self.live is not None:
                try:
                    self.live.flush(timeout_sec=2.0)
                    self.live.disconnect()
                except Exception as err:
                    log.warning("live viewer: %s", err)


class _Rows:
    """Rows of one key waiting for the next block."""

    def __init__(self) -> None:
        self.ticks: list[int] = []
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = (np.array(self.ticks, np.int64), np.array(self.times), np.stack(self.rows))
        self.ticks, self.times, self.rows = [], [], []
        return out


class _History:
    """Per-tick values of one key seen so far, looked up by tick (the scene joins keys)."""

    def __init__(self, width: int) -> None:
        self.ticks = np.zeros(0, np.int64)
        self.values = np.zeros((0, width))

    def add(self, ticks: np.ndarray, values: np.ndarray) -> None:
        self.ticks = np.concatenate([self.ticks, ticks])
        self.values = np.concatenate([self.values, values])
        if np.any(np.diff(self.ticks) <= 0):  # keep the last row of each tick, in tick order
            last = len(self.ticks) - 1 - np.unique(self.ticks[::-1], return_index=True)[1]
            self.ticks, self.values = self.ticks[last], self.values[last]

    def lookup(self, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(found mask, values of the found ticks)."""
        i = np.clip(np.searchsorted(self.ticks, ticks), 0, max(len(self.ticks) - 1, 0))
        found = (self.ticks[i] == ticks) if len(self.ticks) else np.zeros(len(ticks), bool)
        return found, self.values[i[found]]


def _last(ticks: np.ndarray) -> int:
    return int(ticks[-1]) if len(ticks) else -1


PROPERTIES_EVERY = 10  # flushes between provisional properties (the JSON beside has each)
_FIRST = (PLATFORM.key, SENSORS.key)  # the scene of a truth row needs its platform and sensors


class RrdEpisodeWriter:
    """The recorder node's `EpisodeWriter` for `.rrd`: every message, the scene, properties."""

    def __init__(
        self,
        path: str | Path,
        name: str | None = None,
        viewer_url: str | None = None,
        scene: bool = True,
    ) -> None:
        self.path = Path(path)
        self.summary_path = self.path.with_suffix(".json")
        self.writer = RrdWriter(self.path, name or self.path.stem, viewer_url, scene)
        self._rows: dict[str, _Rows] = {}
        self._platform = _History(6)
        self._loads = _History(2)
        self._truth: list[tuple[np.ndarray, ...]] = []  # truth blocks waiting for the scene
        self._flushes = 0

    def write(self, key: str, tick: int, sim_time: float, values: np.ndarray) -> None:
        rows = self._rows.get(key)
        if rows is None:
            rows = self._rows[key] = _Rows()
        rows.ticks.append(tick)
        rows.times.append(sim_time)
        rows.rows.append(values)

    def flush(self, summary: dict[str, Any] | None = None, final: bool = False) -> None:
        order = sorted(self._rows, key=lambda k: (k not in _FIRST, k == TRUTH.key, k))
        for key in order:
            rows = self._rows[key]
            if rows.rows:
                self._block(key, *rows.take())
        self._robot_scene()
        if summary is not None:
            # Each write of the properties stays in the file: provisional ones only now and then.
            if final or self._flushes % PROPERTIES_EVERY == 0:
                self.writer.properties({"source": "recorder", **summary})
            self._flushes += 1
        self.writer.flush()  # the blocks are in the file before the summary that counts them
        if summary is not None:
            write_json(self.summary_path, summary)

    def close(self, summary: dict[str, Any]) -> None:
        try:
            self.flush(summary, final=True)
        finally:
            self.writer.close()

    def _block(self, key: str, ticks: np.ndarray, times: np.ndarray, data: np.ndarray) -> None:
        self.writer.messages(key, ticks, times, data)
        scene = self.writer.scene
        if scene is None:
            return
        if key == PLATFORM.key:
            pose = data[:, PLATFORM.slices["pose"]]
            scene.platform(ticks, times, pose)
            self._platform.add(ticks, pose)
        elif key == SENSORS.key:
            scene.joints(ticks, times, data[:, SENSORS.slices["joint_pos"]])
            fz = np.column_stack(
                [data[:, SENSORS.slices[f]][:, 2] for f in ("ft_left", "ft_right")]
            )
            self._loads.add(ticks, fz)
        elif key == STABILIZER.key:
            scene.actions(ticks, times, data[:, STABILIZER.slices["active"]])
        elif key == TRUTH.key:
            self._truth.append((ticks, times, data))

    def _robot_scene(self) -> None:
        """Scene of the truth rows whose platform and sensors are in; the rest waits."""
        scene = self.writer.scene
        if scene is None or not self._truth:
            return
        ticks, times, data = (np.concatenate(p) for p in zip(*self._truth, strict=True))
        has_p, _ = self._platform.lookup(ticks)
        has_l, _ = self._loads.lookup(ticks)
        ready = has_p & has_l
        waiting = ~ready & (
            (ticks > _last(self._platform.ticks)) | (ticks > _last(self._loads.ticks))
        )
        self._truth = [(ticks[waiting], times[waiting], data[waiting])] if waiting.any() else []
        if not ready.any():
            return
        _, pose = self._platform.lookup(ticks[ready])
        _, loads = self._loads.lookup(ticks[ready])
        d = data[ready]
        t = TRUTH.slices
        scene.robot(
            ticks[ready],
            times[ready],
            base_pos=d[:, t["base_pos"]],
            base_quat=d[:, t["base_quat"]],
            joints=d[:, t["joint_pos"]],
            platform_pose=pose,
            zmp=d[:, t["zmp"]],
            com=d[:, t["com"]],
            loads=loads,
        )


def write_signals(
    path: str | Path,
    signals: Mapping[str, np.ndarray],
    summary: Mapping[str, Any],
    block_s: float | None = None,
    dt: float = CONTROL_DT,
) -> Path:
    """A run_episode result as `.rrd` with the recorder's layout, plus its JSON summary.

    Messages get the schema's keys and fields; a command exists for every tick but the last
    (run_episode computes none there); what the schema lacks goes under ``episode/``. The
    episode is complete, so by default each entity is one block (fewer chunks read faster).
    """
    path = Path(path)
    times = np.asarray(signals[TIME], np.float64)
    n = len(times)
    ticks = np.arange(n, dtype=np.int64)
    blocks, rest = schema_blocks(dict(signals))
    writer = RrdWriter(path, path.stem)
    try:
        step = max(1, n) if block_s is None else max(1, round(block_s / dt))
        for start in range(0, n, step):
            sl = slice(start, min(n, start + step))
            for key, values in blocks.items():
                stop = sl.stop if key != COMMAND.key else min(sl.stop, n - 1)
                if stop > sl.start:
                    part = slice(sl.start, stop)
                    writer.fields(
                        key, ticks[part], times[part], {f: v[part] for f, v in values.items()}
                    )
            for name, values in rest.items():
                writer.signal(name, ticks[sl], times[sl], values[sl])
        if writer.scene is not None:
            _episode_scene(writer.scene, ticks, times, signals)
        writer.properties({"source": "run_episode", **summary})
    finally:
        writer.close()
    write_json(path.with_suffix(".json"), summary)
    return path


def _episode_scene(
    scene: Scene, ticks: np.ndarray, times: np.ndarray, s: Mapping[str, np.ndarray]
) -> None:
    """The 3D scene from run_episode signals; the base pose is reconstructed if absent."""
    pose = np.asarray(s["platform_pose"])
    scene.platform(ticks, times, pose)
    scene.joints(ticks, times, s["joint_pos"])
    if "active" in s:
        scene.actions(ticks, times, np.asarray(s["active"]))
    loads = np.asarray(s["ft"])[:, :, 2]
    if "base_pos" in s and "base_quat" in s:
        base_pos, base_quat = s["base_pos"], s["base_quat"]
    else:
        base_pos, base_quat = scene.view.base_on_platform(s["joint_pos"], pose, s["flip"], loads)
    scene.robot(
        ticks,
        times,
        base_pos=base_pos,
        base_quat=base_quat,
        joints=s["joint_pos"],
        platform_pose=pose,
        zmp=s["zmp"],
        com=s["com"],
        loads=loads,
    )
