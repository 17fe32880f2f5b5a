"""Transition datasets ⟨x, I, Δθ̈, r, x'⟩ as parquet, laid out like LeRobot v3 (DESIGN §14).

    DIR/meta/info.json                               fps, features (dtype, shape, names), paths
    DIR/meta/stats.json                              per-feature count, mean, std, min, max
    DIR/meta/tasks.parquet                           the one task
    DIR/meta/episodes/chunk-000/file-000.parquet     one row per episode: its properties, rows
    DIR/data/chunk-000/file-000.parquet              one row per transition

Rows come from `gss.learning.transitions.episode_rows`, the one rule for pairing ticks (never
across episodes). The build reads every recording before the output appears: it writes into a
temporary folder renamed into place at the end, so a bad input fails naming the file and leaves
nothing half-written, and the inputs are never changed (unless asked to repair them).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gss.learning.transitions import Transitions, episode_rows

FPS = 200
CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "gorobot2"
TASK = "stand on the moving platform"
FILES_PER_CHUNK = 1000
ROWS_PER_FILE = 50_000  # ~115 MB of transitions per data file
ROWS_PER_GROUP = 20_000
PARQUET_COMPRESSION = "zstd"  # wrote faster than snappy here, and smaller
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
RECORDING_SUFFIXES = (".rrd",)
# Per-episode properties kept as columns of the episodes table (the full summary is JSON too).
EPISODE_PROPERTIES = {
    "controller": pa.string(),
    "motion": pa.string(),
    "preset": pa.string(),
    "impact": pa.string(),
    "seed": pa.int64(),
    "duration": pa.float64(),
    "success": pa.bool_(),
    "failure_time": pa.float64(),
    "failure_reason": pa.string(),
    "aborted": pa.string(),
    "source": pa.string(),
    "package_version": pa.string(),
}


class DatasetError(ValueError):
    """A dataset that cannot be built or read; the message names the file."""


INDEX_FEATURES = {
    "episode_index": "int64",
    "frame_index": "int64",
    "timestamp": "float64",
    "index": "int64",
    "task_index": "int64",
}
_ARROW = {"float64": pa.float64(), "int8": pa.int8(), "int64": pa.int64(), "bool": pa.bool_()}


def _names() -> dict[str, tuple[str, ...]]:
    from gss.control.actions import ACTION_NAMES
    from gss.estimation.system_variables import VARIABLE_NAMES
    from robot_io.robot_model import JOINT_NAMES

    return {
        "x": VARIABLE_NAMES,
        "x_next": VARIABLE_NAMES,
        "active": ACTION_NAMES,
        "level": ACTION_NAMES,
        "q": ACTION_NAMES,
        "ddtheta": JOINT_NAMES,
    }


def features(rows: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Every data column: dtype, shape and component names. The transition columns are those
    `episode_rows` returns (its ``tick`` is ``frame_index``), named from the schema's lists."""
    names = _names()
    out: dict[str, dict[str, Any]] = {
        k: {"dtype": t, "shape": [1], "names": None} for k, t in INDEX_FEATURES.items()
    }
    for name, v in rows.items():
        if name == "tick":
            continue
        dtype = np.dtype(v.dtype).name
        if dtype not in _ARROW:
            raise DatasetError(f"transition column {name} has dtype {dtype}")
        width = v.shape[1] if v.ndim == 2 else 1
        labels = names.get(name)
        if labels is not None and len(labels) != width:
            labels = None
        out[name] = {"dtype": dtype, "shape": [width], "names": list(labels) if labels else None}
    return out


def _schema(feats: dict[str, dict[str, Any]]) -> pa.Schema:
    cols = []
    for name, ft in feats.items():
        t = _ARROW[ft["dtype"]]
        width = ft["shape"][0]
        cols.append(pa.field(name, pa.list_(t, width) if width > 1 else t))
    return pa.schema(cols)


def recording_files(paths: Iterable[str | Path]) -> list[Path]:
    """The recordings named, and those under named folders (recursively), in sorted order."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(
                f
                for f in p.rglob("*")
                if f.suffix in RECORDING_SUFFIXES and not f.name.startswith(".")
            )
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such recording or folder")
    if not out:
        raise DatasetError(f"no recordings (.rrd) under {', '.join(map(str, paths))}")
    return out


def _table(
    rows: dict[str, np.ndarray], episode: int, start: int, t: np.ndarray, schema: pa.Schema
) -> pa.Table:
    n = len(rows["reward"])
    cols = {
        **rows,
        "episode_index": np.full(n, episode, np.int64),
        "frame_index": rows["tick"],
        "timestamp": t[rows["tick"]],
        "index": np.arange(start, start + n, dtype=np.int64),
        "task_index": np.zeros(n, np.int64),
    }
    extra = set(rows) - set(schema.names) - {"tick"}
    if extra:
        raise ValueError(f"transition columns {sorted(extra)} not in the dataset's features")
    arrays = []
    for fld in schema:
        v = np.asarray(cols[fld.name])
        if pa.types.is_fixed_size_list(fld.type):
            if v.ndim != 2 or v.shape[1] != fld.type.list_size:
                raise ValueError(
                    f"{fld.name} has shape {v.shape[1:]}, the dataset {fld.type.list_size}"
                )
            flat = pa.array(np.ascontiguousarray(v).reshape(-1), fld.type.value_type)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, fld.type.list_size))
        else:
            arrays.append(pa.array(v.reshape(n), fld.type))
    return pa.Table.from_arrays(arrays, schema=schema)


@dataclass
class _Stats:
    """Running per-feature count, sum, sum of squares, min and max (vectorised per episode)."""

    acc: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def add(self, rows: dict[str, np.ndarray]) -> None:
        for name, v in rows.items():
            if name == "tick":
                continue
            v = np.asarray(v, float).reshape(len(rows["reward"]), -1)
            part = [
                np.array(len(v)),
                v.sum(0),
                (v * v).sum(0),
                v.min(0, initial=np.inf),
                v.max(0, initial=-np.inf),
            ]
            old = self.acc.get(name)
            self.acc[name] = (
                part
                if old is None
                else [
                    old[0] + part[0],
                    old[1] + part[1],
                    old[2] + part[2],
                    np.minimum(old[3], part[3]),
                    np.maximum(old[4], part[4]),
                ]
            )

    def as_dict(self) -> dict[str, dict[str, list[float]]]:
        out = {}
        for name, (n, s, ss, lo, hi) in self.acc.items():
            n = max(int(n), 1)
            mean = s / n
            out[name] = {
                "count": [int(n)],
                "mean": mean.tolist(),
                "std": np.sqrt(np.maximum(ss / n - mean**2, 0.0)).tolist(),
                "min": lo.tolist(),
                "max": hi.tolist(),
            }
        return out


def _episode_record(props: dict[str, Any], path: Path) -> dict[str, Any]:
    rec: dict[str, Any] = {}
    for name, typ in EPISODE_PROPERTIES.items():
        v = props.get(name)
        if v is None:
            rec[name] = None
        elif typ == pa.string():
            rec[name] = str(v)
        elif typ == pa.bool_():
            rec[name] = bool(v)
        elif typ == pa.int64():
            rec[name] = int(v)
        else:
            rec[name] = float(v)
    rec["recording"] = str(path)
    rec["summary_json"] = json.dumps(
        {k: v for k, v in props.items() if k != "recording"}, default=str
    )
    return rec


@dataclass
class BuildResult:
    out: Path
    episodes: int
    transitions: int
    skipped: list[str]
    seconds: float

    @property
    def rate(self) -> float:
        return self.transitions / self.seconds if self.seconds > 0 else float("nan")


Reader = Callable[[Path], tuple[dict[str, Any], dict[str, np.ndarray]]]


def _read(path: Path, repair: bool) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    from gss.recording.rrd_reader import RecordingError, read_episode

    try:
        return read_episode(path)
    except RecordingError:
        if not repair:
            raise
    from gss.recording.repair import repair as repair_file

    repair_file(path)  # keeps the original as <name>.rrd.orig
    return read_episode(path)


def build_dataset(
    sources: Iterable[str | Path],
    out: str | Path,
    *,
    overwrite: bool = False,
    repair: bool = False,
    skip_bad: bool = False,
    rows_per_file: int = ROWS_PER_FILE,
    progress: bool = True,
) -> BuildResult:
    """Write the transitions of every recording under ``sources`` as a dataset at ``out``."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    files = recording_files(sources)
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise DatasetError(f"{out} exists and is not empty (use --overwrite to replace it)")
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    feats: dict[str, dict[str, Any]] = {}
    schema: pa.Schema | None = None
    writer: _DataWriter | None = None
    stats, episodes, skipped = _Stats(), [], []
    try:
        for path in tqdm(files, unit="rec", desc="dataset", disable=not progress, leave=False):
            try:
                props, sig = _read(path, repair)
                rows = episode_rows(sig)
            except (ValueError, OSError) as err:
                msg = str(err) if str(path) in str(err) else f"{path}: {err}"
                if not skip_bad:
                    raise DatasetError(msg) from None
                skipped.append(msg)
                continue
            if len(rows["reward"]) == 0:
                skipped.append(f"{path}: no transitions (a single tick)")
                continue
            if writer is None:  # the first episode fixes the columns
                feats = features(rows)
                schema = _schema(feats)
                writer = _DataWriter(tmp, schema, rows_per_file)
            ep = len(episodes)
            start = writer.rows
            try:
                table = _table(rows, ep, start, np.asarray(sig["t"]), schema)
            except ValueError as err:
                raise DatasetError(f"{path}: {err}") from None
            chunk, file = writer.add(table)
            stats.add(rows)
            episodes.append(
                {
                    "episode_index": ep,
                    "length": len(rows["reward"]),
                    "dataset_from_index": start,
                    "dataset_to_index": writer.rows,
                    "data/chunk_index": chunk,
                    "data/file_index": file,
                    **_episode_record(props, path),
                }
            )
        if writer is None or not episodes:
            raise DatasetError(
                f"no transitions in {len(files)} recording(s): " + "; ".join(skipped[:3])
            )
        writer.close()
        _write_meta(tmp, feats, episodes, stats, writer, files, skipped)
        _swap_into_place(tmp, out)
    except BaseException:
        if writer is not None:
            writer.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return BuildResult(out, len(episodes), writer.rows, skipped, time.perf_counter() - t0)


class _DataWriter:
    """Data files of about ``rows_per_file`` rows; an episode never spans two files."""

    def __init__(self, root: Path, schema: pa.Schema, rows_per_file: int) -> None:
        self.root, self.schema, self.rows_per_file = root, schema, max(1, rows_per_file)
        self.rows = 0
        self.files: list[str] = []
        self._writer: pq.ParquetWriter | None = None
        self._in_file = 0
        self._pending: list[pa.Table] = []

    def add(self, table: pa.Table) -> tuple[int, int]:
        if self._writer is None or self._in_file >= self.rows_per_file:
            self._open()
        self._pending.append(table)
        self._in_file += table.num_rows
        self.rows += table.num_rows
        if sum(t.num_rows for t in self._pending) >= ROWS_PER_GROUP:
            self._write_pending()
        index = len(self.files) - 1
        return index // FILES_PER_CHUNK, index % FILES_PER_CHUNK

    def _open(self) -> None:
        self._finish_file()
        index = len(self.files)
        rel = DATA_PATH.format(
            chunk_index=index // FILES_PER_CHUNK, file_index=index % FILES_PER_CHUNK
        )
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = pq.ParquetWriter(path, self.schema, compression=PARQUET_COMPRESSION)
        self.files.append(rel)
        self._in_file = 0

    def _write_pending(self) -> None:
        if self._pending and self._writer is not None:
            self._writer.write_table(pa.concat_tables(self._pending))
        self._pending = []

    def _finish_file(self) -> None:
        self._write_pending()
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def close(self) -> None:
        self._finish_file()


def _write_meta(
    root: Path,
    feats: dict,
    episodes: list[dict],
    stats: _Stats,
    writer: _DataWriter,
    files: list[Path],
    skipped: list[str],
) -> None:
    from gss.recording.rrd_writer import package_version
    from gss.schema import SCHEMA_VERSION

    meta = root / "meta"
    ep_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    props = {
        **{k: v for k, v in EPISODE_PROPERTIES.items()},
        "recording": pa.string(),
        "summary_json": pa.string(),
    }
    ep_schema = pa.schema(
        [
            ("episode_index", pa.int64()),
            ("length", pa.int64()),
            ("dataset_from_index", pa.int64()),
            ("dataset_to_index", pa.int64()),
            ("data/chunk_index", pa.int64()),
            ("data/file_index", pa.int64()),
            *props.items(),
        ]
    )
    pq.write_table(pa.Table.from_pylist(episodes, schema=ep_schema), ep_path)
    pq.write_table(
        pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([TASK])}),
        meta / "tasks.parquet",
    )
    (meta / "stats.json").write_text(json.dumps(stats.as_dict()))
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "fps": FPS,
        "total_episodes": len(episodes),
        "total_frames": writer.rows,
        "total_tasks": 1,
        "chunks_size": FILES_PER_CHUNK,
        "data_files": writer.files,
        "data_path": DATA_PATH,
        "episodes_path": EPISODES_PATH,
        "splits": {"train": f"0:{len(episodes)}"},
        "features": feats,
        "gss": {
            "schema_version": SCHEMA_VERSION,
            "package_version": package_version(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "recordings": len(files),
            "skipped": skipped,
            "transition": "tick t -> t+1 of one episode; the last tick is kept only as a "
            "terminal failure (gss.learning.transitions)",
        },
    }
    (meta / "info.json").write_text(json.dumps(info, indent=2))


def _swap_into_place(tmp: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# -- reading ----------------------------------------------------------------------------------
def read_info(root: str | Path) -> dict[str, Any]:
    path = Path(root) / "meta" / "info.json"
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{root}: not a dataset (no meta/info.json)") from None
    except ValueError as err:
        raise DatasetError(f"{path}: not valid JSON ({err})") from None
    if info.get("codebase_version") != CODEBASE_VERSION or "features" not in info:
        raise DatasetError(f"{path}: not a {CODEBASE_VERSION} gss dataset")
    return info


def load_episodes(root: str | Path) -> pa.Table:
    """The episodes table (one row per episode with its properties)."""
    root = Path(root)
    files = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    if not files:
        raise DatasetError(f"{root}: no meta/episodes parquet")
    return pa.concat_tables([pq.read_table(f) for f in files])


def _column(table: pa.Table, name: str, width: int | None, dtype: type) -> np.ndarray:
    col = table.column(name).combine_chunks()
    if width is None:
        return col.to_numpy(zero_copy_only=False).astype(dtype, copy=False)
    flat = col.values.to_numpy(zero_copy_only=False)
    return flat.astype(dtype, copy=False).reshape(len(col), width)


def load_dataset(root: str | Path) -> Transitions:
    """A dataset's transitions, for training (episode = episode_index, tick = frame_index)."""
    root = Path(root)
    info = read_info(root)
    feats = info["features"]
    paths = [root / f for f in info.get("data_files", [])]
    missing = [str(p) for p in paths if not p.exists()]
    if missing or not paths:
        raise DatasetError(f"{root}: data files missing: {', '.join(missing) or 'none listed'}")
    try:
        table = pa.concat_tables([pq.read_table(p) for p in paths])
    except (pa.ArrowInvalid, OSError) as err:
        raise DatasetError(f"{root}: unreadable data file ({err})") from None
    if table.num_rows != info["total_frames"]:
        raise DatasetError(f"{root}: {table.num_rows} rows, info.json says {info['total_frames']}")
    dtypes = {"float64": np.float64, "int8": np.int8, "int64": np.int64, "bool": np.bool_}
    renamed = {"episode": "episode_index", "tick": "frame_index"}
    columns = {}
    for name in Transitions.__dataclass_fields__:
        col = renamed.get(name, name)
        if col not in feats or col not in table.column_names:
            raise DatasetError(f"{root}: no '{col}' column (built by another version?)")
        ft = feats[col]
        width = ft["shape"][0]
        columns[name] = _column(table, col, width if width > 1 else None, dtypes[ft["dtype"]])
    return Transitions(**columns)
