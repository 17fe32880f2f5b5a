"""An episode's messages as plain numpy: ``<episode>.npz`` with ``<key>#ticks``, ``#sim_time``,
``#data`` and ``#columns`` per message key (no pickles), and its JSON summary beside it.

The same content as the recorder's ``.rrd`` for users without rerun; a recorder writer
(``write``/``flush``/``close``), and `read_npz_streams` reads it back as `Stream`s.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from gss.recording.streams import Stream
from gss.schema import spec_for_key

SEP = "#"  # between key and array name; never part of a key


class _Stream:
    def __init__(self, columns: list[str]) -> None:
        self.columns = np.array(columns)
        self.ticks: list[int] = []
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []
        self.done = (np.zeros(0, np.uint64), np.zeros(0), np.zeros((0, len(columns))))

    def consolidate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.rows:
            new = (np.array(self.ticks, np.uint64), np.array(self.times), np.stack(self.rows))
            self.done = tuple(  # type: ignore[assignment]
                np.concatenate((old, add)) for old, add in zip(self.done, new, strict=True)
            )
            self.ticks, self.times, self.rows = [], [], []
        return self.done


class NpzEpisodeWriter:
    """``<episode>.npz`` with ``<key>#ticks``, ``#sim_time``, ``#data`` and ``#columns`` per key,
    rewritten atomically on each flush, plus ``<episode>.json`` with the summary."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.summary_path = self.path.with_suffix(".json")
        self._streams: dict[str, _Stream] = {}

    def write(self, key: str, tick: int, sim_time: float, values: np.ndarray) -> None:
        stream = self._streams.get(key)
        if stream is None:
            spec = spec_for_key(key)
            names = spec.names() if spec else [str(i) for i in range(len(values))]
            stream = self._streams[key] = _Stream(names)
        stream.ticks.append(tick)
        stream.times.append(sim_time)
        stream.rows.append(values)

    def flush(self, summary: dict[str, Any] | None = None) -> None:
        arrays: dict[str, np.ndarray] = {}
        for key, stream in self._streams.items():
            ticks, times, data = stream.consolidate()
            arrays[f"{key}{SEP}ticks"] = ticks
            arrays[f"{key}{SEP}sim_time"] = times
            arrays[f"{key}{SEP}data"] = data
            arrays[f"{key}{SEP}columns"] = stream.columns
        _atomic_write(self.path, lambda f: np.savez(f, **arrays))
        if summary is not None:
            text = json.dumps(summary, indent=2).encode()
            _atomic_write(self.summary_path, lambda f: f.write(text))

    def close(self, summary: dict[str, Any]) -> None:
        self.flush(summary)


def _atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        write(f)
    os.replace(tmp, path)


def read_npz_streams(path: str | Path) -> dict[str, Stream]:
    """``{key: Stream}`` of an ``.npz`` episode that `NpzEpisodeWriter` wrote."""
    with np.load(path, allow_pickle=False) as f:
        keys = sorted({name.rsplit(SEP, 1)[0] for name in f.files})
        return {
            k: Stream(
                f[f"{k}{SEP}ticks"],
                f[f"{k}{SEP}sim_time"],
                f[f"{k}{SEP}data"],
                [str(c) for c in f[f"{k}{SEP}columns"]],
            )
            for k in keys
        }
