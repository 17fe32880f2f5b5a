"""Read `.rrd` recordings back: per-key streams, or run_episode-style per-tick signals.

Only rerun's own chunk reader (`rr.chunk.RrdReader(path).stream()`, docs/recordings.md) and pyarrow:
each chunk's record batch gives the tick timeline and the float64 Scalars, which are reshaped
without a per-row loop. Derived viewer entities (``world/``, ``view/``) are skipped. Values
come back exactly as written; header times come from the key's float64 component, not from
the nanosecond timeline.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from gss.control.reward import reward
from gss.recording import layout as L
from gss.recording.signals import FT, FT_FIELDS, SIGNAL_FIELDS, TIME
from gss.recording.streams import Stream
from gss.schema import SENSORS, spec_for_key


class RecordingError(ValueError):
    """A recording that cannot be read (truncated, not an .rrd, or lacking what is asked)."""


@dataclass
class _Entity:
    ticks: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        ticks = np.concatenate(self.ticks)
        values = np.concatenate(self.values)
        if np.any(np.diff(ticks) < 0):  # chunks out of order: a stable sort keeps repeats' order
            order = np.argsort(ticks, kind="stable")
            ticks, values = ticks[order], values[order]
        return ticks, values


@dataclass
class RawRecording:
    """Everything the reader keeps from a file: entity arrays and static properties."""

    path: Path
    scalars: dict[str, tuple[np.ndarray, np.ndarray]]  # entity -> (ticks, (n, width))
    headers: dict[str, tuple[np.ndarray, np.ndarray]]  # key -> (ticks, sim_time)
    names: dict[str, list[str]]  # entity -> series names
    properties: dict[str, Any]
    footer: bool


def _list_values(col: pa.Array, n: int, path: Path, entity: str) -> np.ndarray:
    """(n, width) float64 from a list<double> column whose rows all have the same length."""
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    offsets = col.offsets.to_numpy()
    flat = col.values.to_numpy(zero_copy_only=False)[offsets[0] : offsets[-1]]
    width = (offsets[-1] - offsets[0]) // n if n else 0
    if n and (width * n != len(flat) or np.any(np.diff(offsets) != width)):
        raise RecordingError(f"{path}: {entity} has rows of different lengths")
    return np.asarray(flat, np.float64).reshape(n, width)


def _static_value(col: pa.Array) -> Any:
    v = col[len(col) - 1].as_py()  # the last write wins
    return v[0] if isinstance(v, list) and len(v) == 1 else v


def read_raw(path: str | Path) -> RawRecording:
    """All non-derived entities of the file's recording store."""
    import rerun as rr

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording {path}")
    scalars: dict[str, _Entity] = {}
    headers: dict[str, _Entity] = {}
    names: dict[str, list[str]] = {}
    props: dict[str, Any] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = rr.chunk.RrdReader(path)
            if not reader.recordings():
                raise RecordingError(f"{path}: no recording in the file")
            chunks = list(reader.stream())
        except RuntimeError as err:
            raise RecordingError(
                f"{path}: cannot read the recording ({err}); a writer killed mid-write leaves "
                "such a file: repair it with `gss dataset --repair` (gss.recording.repair)"
            ) from None
    footer = not any("no footer" in str(w.message) for w in caught)
    derived = tuple(f"/{r}" for r in L.DERIVED_ROOTS)
    for chunk in chunks:
        entity = chunk.entity_path
        if entity.startswith(derived) or chunk.num_rows == 0:
            continue
        batch = chunk.to_record_batch()
        cols = set(batch.schema.names)
        key = entity.lstrip("/")
        if chunk.is_static:
            if entity == L.PROPERTIES_ENTITY:
                props.update(
                    {c: _static_value(batch.column(c)) for c in cols if c != "rerun.controls.RowId"}
                )
            elif L.SERIES_NAMES in cols:
                names[key] = list(_static_value(batch.column(L.SERIES_NAMES)) or [])
            continue
        if L.TICK not in cols:
            continue
        ticks = batch.column(L.TICK).to_numpy().astype(np.int64)
        if L.SCALARS in cols:
            e = scalars.setdefault(key, _Entity())
            e.ticks.append(ticks)
            e.values.append(_list_values(batch.column(L.SCALARS), len(ticks), path, key))
        if L.HEADER in cols:
            e = headers.setdefault(key, _Entity())
            e.ticks.append(ticks)
            e.values.append(_list_values(batch.column(L.HEADER), len(ticks), path, key)[:, 0])
    return RawRecording(
        path,
        {k: e.arrays() for k, e in scalars.items()},
        {k: e.arrays() for k, e in headers.items()},
        names,
        _properties(props),
        footer,
    )


def _properties(raw: dict[str, Any]) -> dict[str, Any]:
    props = {k: v for k, v in raw.items() if k not in (L.SUMMARY, L.SIGNAL_INFO)}
    if L.SUMMARY in raw:
        props.update(json.loads(raw[L.SUMMARY]))
    if L.SIGNAL_INFO in raw:
        props[L.SIGNAL_INFO] = json.loads(raw[L.SIGNAL_INFO])
    return props


def _align(
    ticks: np.ndarray, values: np.ndarray, at: np.ndarray, fill: float, what: str
) -> np.ndarray:
    """``values`` (rows at ``ticks``) on the ticks ``at``; ``fill`` where a tick has no row."""
    if ticks.shape == at.shape and np.array_equal(ticks, at):
        return values
    if np.any(np.diff(ticks) == 0):
        raise RecordingError(f"{what}: repeated ticks, cannot align to the messages")
    out = np.full((len(at), *values.shape[1:]), fill)
    i = np.clip(np.searchsorted(ticks, at), 0, max(len(ticks) - 1, 0))
    hit = ticks[i] == at if len(ticks) else np.zeros(len(at), bool)
    out[hit] = values[i[hit]]
    return out


def streams(raw: RawRecording) -> dict[str, Stream]:
    """Per-key streams with the schema's columns (NaN for a field the file lacks)."""
    out = {}
    for key, (ticks, times) in raw.headers.items():
        spec = spec_for_key(key)
        children = {
            e.rsplit("/", 1)[1]: v for e, v in raw.scalars.items() if e.rsplit("/", 1)[0] == key
        }
        if spec is not None and set(children) <= set(spec.slices):
            data = np.full((len(ticks), spec.size), np.nan)
            for name, (fticks, values) in children.items():
                data[:, spec.slices[name]] = _align(
                    fticks, values, ticks, np.nan, f"{raw.path}: {key}/{name}"
                )
            columns = spec.names()
        else:
            parts, columns = [], []
            for name, (fticks, values) in children.items():
                parts.append(_align(fticks, values, ticks, np.nan, f"{raw.path}: {key}/{name}"))
                labels = raw.names.get(f"{key}/{name}") or [str(i) for i in range(values.shape[1])]
                columns += labels if name == "values" else [f"{name}.{c}" for c in labels]
            data = np.hstack(parts) if parts else np.zeros((len(ticks), 0))
        out[key] = Stream(ticks.astype(np.uint64), times, data, columns)
    return out


def load_streams(path: str | Path) -> dict[str, Stream]:
    """``{key: Stream}`` of an `.rrd` file (what `load_recording` gives for `.npz`)."""
    return streams(read_raw(path))


def signals(raw: RawRecording) -> dict[str, np.ndarray]:
    """Per-tick arrays named as `gss.episode.run.run_episode`'s, one row per sensors tick.

    A signal whose messages lack a tick (a run_episode's last command) reads 0 there, as in
    run_episode's own arrays; reward is Eq. 19 when the file has none but has θ^d.
    """
    if SENSORS.key not in raw.headers:
        raise RecordingError(f"{raw.path}: no {SENSORS.key} messages")
    at, t = raw.headers[SENSORS.key]
    if np.any(np.diff(at) <= 0):
        raise RecordingError(f"{raw.path}: {SENSORS.key} ticks are not strictly increasing")
    out: dict[str, np.ndarray] = {TIME: t}
    for name, (key, fld, dtype) in SIGNAL_FIELDS.items():
        entity = L.field_entity(key, fld)
        if entity in raw.scalars:
            values = _align(*raw.scalars[entity], at, 0.0, f"{raw.path}: {entity}")
            spec = spec_for_key(key)
            width = spec.slices[fld].stop - spec.slices[fld].start if spec else values.shape[1]
            out[name] = (values[:, 0] if width == 1 else values).astype(dtype)
    ft = [L.field_entity(SENSORS.key, f) for f in FT_FIELDS]
    if all(e in raw.scalars for e in ft):
        out[FT] = np.stack([_align(*raw.scalars[e], at, 0.0, e) for e in ft], axis=1)
    for name, info in raw.properties.get(L.SIGNAL_INFO, {}).items():
        entity = L.field_entity(f"{L.EPISODE}/{name}", "values")
        if entity in raw.scalars:
            values = _align(*raw.scalars[entity], at, 0.0, f"{raw.path}: {entity}")
            out[name] = values.reshape(len(at), *info["shape"]).astype(np.dtype(info["dtype"]))
    if "reward" not in out and {"theta_d", "joint_pos", "failed"} <= set(out):
        from robot_io.robot_model import load_params

        p = load_params()
        out["reward"] = reward(out["theta_d"], out["joint_pos"], p.upper - p.lower, out["failed"])
    return out


def read_episode(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(properties, signals) of one `.rrd` episode (the recorder's or a saved run_episode);
    ``properties["recording"]`` says whether the file was closed cleanly (``footer``)."""
    path = Path(path)
    raw = read_raw(path)
    props = dict(raw.properties)
    props["recording"] = {"path": str(path), "footer": raw.footer}
    return props, signals(raw)


__all__ = ["RecordingError", "load_streams", "read_episode", "read_raw", "signals", "streams"]
