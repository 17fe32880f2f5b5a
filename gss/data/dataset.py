"""Transition datasets ⟨x, I, Δθ̈, r, x'⟩ as parquet in LeRobot v3's layout, which LeRobot loads,
edits and plots itself.

    DIR/meta/info.json                               fps, features (dtype, shape, names), paths
    DIR/meta/stats.json                              per-feature min, max, mean, std, count, q01…q99
    DIR/meta/tasks.parquet                           the one task (a pandas index named ``task``)
    DIR/meta/episodes/chunk-000/file-000.parquet     LeRobot's episode columns: tasks, row range,
                                                     file indices, stats/<feature>/<stat>
    DIR/meta/gss/episodes.parquet                    gss's per-episode properties (LeRobot
                                                     leaves meta/gss alone)
    DIR/meta/gss/info.json                           gss's schema and package versions, inputs
    DIR/data/chunk-000/file-000.parquet              one row per transition

Rows come from `gss.data.transitions.episode_rows`, the one rule for pairing ticks (never
across episodes), stored under LeRobot's names (`COLUMNS`). The build reads every recording
before the output appears: it writes into a temporary folder renamed into place at the end, so a
bad input fails naming the file and leaves nothing half-written, and the inputs are never changed
(unless asked to repair them). Datasets of the earlier layout (the transition names as columns,
all properties in the episodes table) are still read.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gss.data.recordings import recording_files
from gss.data.sources import is_dataset
from gss.data.transitions import Transitions, episode_rows

FPS = 200
CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "gorobot2"
TASK = "stand on the moving platform"
FILES_PER_CHUNK = 1000
ROWS_PER_FILE = 50_000  # ~115 MB of transitions per data file
ROWS_PER_GROUP = 20_000
EPISODES_PER_FILE = 1000
DATA_FILES_SIZE_IN_MB = 100  # LeRobot's limit when it appends; gss rotates by rows_per_file
VIDEO_FILES_SIZE_IN_MB = 200  # LeRobot's default; no videos here
PARQUET_COMPRESSION = "zstd"  # wrote faster than snappy here, and smaller
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
GSS_EPISODES_PATH = "meta/gss/episodes.parquet"
GSS_INFO_PATH = "meta/gss/info.json"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
# Transition column -> dataset feature. LeRobot's names where one fits, so its policies and viewer
# find them: what the policy sees (observation.state), what the stabilizer commands (action: the
# joint accelerations Δθ̈ it chose, after clipping — the servo targets are Δθ̈ integrated from the
# joint state, not a choice of their own), and the step's outcome (next.*; next.done is a fall,
# the transition nothing is bootstrapped from, not the end of the recorded time). The rest go
# under gss.*, which LeRobot's policy features and viewer skip.
COLUMNS = {
    "x": "observation.state",
    "ddtheta": "action",
    "reward": "next.reward",
    "terminal": "next.done",
    "x_next": "next.observation.state",
    "active": "gss.active",
    "level": "gss.level",
    "q": "gss.q",
    "stance": "gss.stance",
}
SUCCESS = "next.success"  # true on the last transition of an episode that succeeded
# gss's per-episode properties (meta/gss/episodes.parquet; the full summary is JSON too).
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
    "recording": pa.string(),
    "summary_json": pa.string(),
}


class DatasetError(ValueError):
    """A dataset that cannot be built or read; the message names the file."""


_ARROW = {
    "float64": pa.float64(),
    "float32": pa.float32(),
    "int8": pa.int8(),
    "int64": pa.int64(),
    "bool": pa.bool_(),
}


def feature_name(column: str) -> str:
    """The dataset feature of a transition column (`COLUMNS`, else ``gss.<column>``)."""
    return COLUMNS.get(column, f"gss.{column}")


def _names() -> dict[str, tuple[str, ...]]:
    from gss.control.actions import ACTION_NAMES
    from gss.estimation.system_variables import VARIABLE_NAMES
    from robot_io.robot_model import JOINT_NAMES

    return {
        "observation.state": VARIABLE_NAMES,
        "next.observation.state": VARIABLE_NAMES,
        "gss.active": ACTION_NAMES,
        "gss.level": ACTION_NAMES,
        "gss.q": ACTION_NAMES,
        "action": JOINT_NAMES,
    }


def features(columns: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Every data column of `frame_columns`: dtype, shape and component names (the index
    columns last, as LeRobot orders them)."""
    names = _names()
    out: dict[str, dict[str, Any]] = {}
    for name, v in columns.items():
        dtype = np.dtype(v.dtype).name
        if dtype not in _ARROW:
            raise DatasetError(f"transition column {name} has dtype {dtype}")
        width = v.shape[1] if v.ndim == 2 else 1
        labels = names.get(name)
        if labels is not None and len(labels) != width:
            labels = None
        out[name] = {"dtype": dtype, "shape": [width], "names": list(labels) if labels else None}
    return out


def frame_columns(
    rows: dict[str, np.ndarray], episode: int, start: int, t: np.ndarray, success: bool
) -> dict[str, np.ndarray]:
    """One episode's data columns under the dataset's names: the transitions of `episode_rows`
    (its ``tick`` is ``frame_index``), ``next.success`` and LeRobot's index columns."""
    n = len(rows["reward"])
    cols = {feature_name(k): np.asarray(v) for k, v in rows.items() if k != "tick"}
    cols[SUCCESS] = np.arange(n) == (n - 1 if success else -1)
    cols["timestamp"] = np.asarray(t, np.float32)[rows["tick"]]  # LeRobot's dtype for it
    cols["frame_index"] = np.asarray(rows["tick"], np.int64)
    cols["episode_index"] = np.full(n, episode, np.int64)
    cols["index"] = np.arange(start, start + n, dtype=np.int64)
    cols["task_index"] = np.zeros(n, np.int64)
    return cols


def _schema(feats: dict[str, dict[str, Any]]) -> pa.Schema:
    cols = []
    for name, ft in feats.items():
        t = _ARROW[ft["dtype"]]
        width = ft["shape"][0]
        cols.append(pa.field(name, pa.list_(t, width) if width > 1 else t))
    return pa.schema(cols)


def _table(cols: dict[str, np.ndarray], schema: pa.Schema) -> pa.Table:
    """The columns as a table of the dataset's schema; a column the first episode lacked, or of
    another width, is an error (the features are fixed by the first episode)."""
    extra = set(cols) - set(schema.names)
    if extra:
        raise ValueError(f"transition columns {sorted(extra)} not in the dataset's features")
    n = len(cols["index"])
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


# -- statistics, as LeRobot computes and aggregates them ---------------------------------------
Stats = dict[str, dict[str, np.ndarray]]


def _quantile_key(q: float) -> str:
    return f"q{round(q * 100):02d}"


def column_stats(v: np.ndarray) -> dict[str, np.ndarray]:
    """min, max (in the column's dtype), mean, std, count and the quantiles of one column of one
    episode, per component: the per-episode statistics LeRobot keeps in its episodes table."""
    v = np.asarray(v).reshape(len(v), -1)
    f = v.astype(np.float64)
    qs = np.quantile(f, QUANTILES, axis=0)
    return {
        "min": v.min(axis=0),
        "max": v.max(axis=0),
        "mean": f.mean(axis=0),
        "std": f.std(axis=0),
        "count": np.array([len(v)], np.int64),
        **{_quantile_key(q): qs[i] for i, q in enumerate(QUANTILES)},
    }


def aggregate_stats(episodes: list[Stats]) -> Stats:
    """The dataset's statistics from its episodes' (LeRobot's rule, so a dataset LeRobot edits
    agrees with one gss builds): exact min, max, count, mean and std (parallel variance), and
    the quantiles as count-weighted means of the episodes' quantiles."""
    out: Stats = {}
    for name in episodes[0]:
        stack = {k: np.stack([e[name][k] for e in episodes]) for k in episodes[0][name]}
        counts = stack["count"].astype(np.float64)  # (E, 1)
        total = counts.sum(axis=0)
        mean = (stack["mean"] * counts).sum(axis=0) / total
        var = ((stack["std"] ** 2 + (stack["mean"] - mean) ** 2) * counts).sum(axis=0) / total
        out[name] = {
            "min": stack["min"].min(axis=0),
            "max": stack["max"].max(axis=0),
            "mean": mean,
            "std": np.sqrt(var),
            "count": stack["count"].sum(axis=0),
            **{k: (stack[k] * counts).sum(axis=0) / total for k in map(_quantile_key, QUANTILES)},
        }
    return out


def _list_column(values: np.ndarray) -> pa.Array:
    """(episodes, width) values as the list column LeRobot writes (through Python numbers:
    ints as int64, floats as float64, bools as bool)."""
    values = np.asarray(values)
    wide = {"i": np.int64, "u": np.int64, "f": np.float64}.get(values.dtype.kind)
    if wide is not None:
        values = values.astype(wide)
    width = values.shape[1]
    offsets = np.arange(0, values.size + 1, width, dtype=np.int32)
    return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1)))


def _stats_columns(episodes: list[Stats]) -> dict[str, pa.Array]:
    """``stats/<feature>/<stat>`` columns of the episodes table, in LeRobot's order."""
    return {
        f"stats/{name}/{k}": _list_column(np.stack([e[name][k] for e in episodes]))
        for name in episodes[0]
        for k in episodes[0][name]
    }


def _stats_json(stats: Stats) -> dict[str, dict[str, list]]:
    return {name: {k: v.tolist() for k, v in s.items()} for name, s in stats.items()}


# -- per-episode properties -------------------------------------------------------------------
def _episode_record(props: dict[str, Any], path: Path) -> dict[str, Any]:
    """gss's properties of one episode, typed as `EPISODE_PROPERTIES` says."""
    props = {
        **props,
        "recording": str(path),
        "summary_json": json.dumps(
            {k: v for k, v in props.items() if k != "recording"}, default=str
        ),
    }
    cast = {pa.string(): str, pa.bool_(): bool, pa.int64(): int, pa.float64(): float}
    return {
        name: None if props.get(name) is None else cast[typ](props[name])
        for name, typ in EPISODE_PROPERTIES.items()
    }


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


def check_output(out: str | Path, overwrite: bool) -> None:
    """Refuse, before reading anything, an output that would lose or break something: a file
    (or a file where a parent folder should be), a dataset without ``overwrite``, and any other
    non-empty folder even with it (``overwrite`` replaces only a dataset)."""
    out = Path(out)
    existing = next((p for p in (out, *out.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise DatasetError(f"{existing} is a file; --out names the dataset folder")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if not is_dataset(out):
        raise DatasetError(
            f"{out} is not empty and not a dataset (no meta/info.json); "
            "--overwrite replaces only a dataset: choose another --out"
        )
    if not overwrite:
        raise DatasetError(f"{out} already holds a dataset (use --overwrite to replace it)")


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
    out = Path(out)
    check_output(out, overwrite)
    files = recording_files(sources)
    if not files:
        raise DatasetError(f"no recordings (.rrd) under {', '.join(map(str, sources))}")
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    feats: dict[str, dict[str, Any]] = {}
    schema: pa.Schema | None = None
    writer: _DataWriter | None = None
    ep_stats: list[Stats] = []
    episodes: list[dict[str, Any]] = []
    props: list[dict[str, Any]] = []
    skipped: list[str] = []
    try:
        for path in tqdm(files, unit="rec", desc="dataset", disable=not progress, leave=False):
            try:
                summary, sig = _read(path, repair)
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
            ep = len(episodes)
            start = writer.rows if writer is not None else 0
            record = {"episode_index": ep, **_episode_record(summary, path)}
            cols = frame_columns(rows, ep, start, np.asarray(sig["t"]), bool(record["success"]))
            if writer is None:  # the first episode fixes the columns
                feats = features(cols)
                schema = _schema(feats)
                writer = _DataWriter(tmp, schema, rows_per_file)
            try:
                table = _table(cols, schema)
            except ValueError as err:
                raise DatasetError(f"{path}: {err}") from None
            chunk, file = writer.add(table)
            ep_stats.append({name: column_stats(v) for name, v in cols.items()})
            episodes.append(
                {
                    "episode_index": ep,
                    "length": table.num_rows,
                    "data/chunk_index": chunk,
                    "data/file_index": file,
                    "dataset_from_index": start,
                    "dataset_to_index": writer.rows,
                }
            )
            props.append(record)
        if writer is None or not episodes:
            raise DatasetError(
                f"no transitions in {len(files)} recording(s): " + "; ".join(skipped[:3])
            )
        writer.close()
        _write_meta(tmp, feats, episodes, ep_stats, props, writer.rows, len(files), skipped)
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


def _tasks_table() -> pa.Table:
    """meta/tasks.parquet as pandas writes a frame indexed by ``task``, which is how LeRobot
    reads it (``tasks.loc[task].task_index``; an item's ``task`` is the index value)."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": n, "field_name": n, "pandas_type": p, "numpy_type": t, "metadata": None}
            for n, p, t in (("task_index", "int64", "int64"), ("task", "unicode", "object"))
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    table = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([TASK])})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _episodes_table(episodes: list[dict[str, Any]], ep_stats: list[Stats]) -> pa.Table:
    """LeRobot's episodes table: exactly its own columns, in its order, `EPISODES_PER_FILE`
    rows to a file (about 30 kB of statistics each; LeRobot keeps such files under 100 MB)."""
    n = len(episodes)
    ints = {k: pa.array([e[k] for e in episodes], pa.int64()) for k in episodes[0]}
    file = np.arange(n, dtype=np.int64) // EPISODES_PER_FILE
    return pa.table(
        {
            "episode_index": ints.pop("episode_index"),
            "tasks": pa.array([[TASK]] * n, pa.list_(pa.string())),
            "length": ints.pop("length"),
            **ints,
            **_stats_columns(ep_stats),
            "meta/episodes/chunk_index": pa.array(file // FILES_PER_CHUNK),
            "meta/episodes/file_index": pa.array(file % FILES_PER_CHUNK),
        }
    )


def _write_episodes(root: Path, table: pa.Table) -> None:
    """The episodes table in the files its ``meta/episodes/*_index`` columns name."""
    for start in range(0, table.num_rows, EPISODES_PER_FILE):
        part = table.slice(start, EPISODES_PER_FILE)
        path = root / EPISODES_PATH.format(
            chunk_index=part.column("meta/episodes/chunk_index")[0].as_py(),
            file_index=part.column("meta/episodes/file_index")[0].as_py(),
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(part, path)


def _write_meta(
    root: Path,
    feats: dict[str, dict[str, Any]],
    episodes: list[dict[str, Any]],
    ep_stats: list[Stats],
    props: list[dict[str, Any]],
    frames: int,
    recordings: int,
    skipped: list[str],
) -> None:
    from gss.recording.rrd_writer import package_version
    from gss.schema import SCHEMA_VERSION

    meta = root / "meta"
    _write_episodes(root, _episodes_table(episodes, ep_stats))
    (root / GSS_EPISODES_PATH).parent.mkdir(parents=True, exist_ok=True)
    gss_schema = pa.schema([("episode_index", pa.int64()), *EPISODE_PROPERTIES.items()])
    pq.write_table(pa.Table.from_pylist(props, schema=gss_schema), root / GSS_EPISODES_PATH)
    pq.write_table(_tasks_table(), meta / "tasks.parquet")
    (meta / "stats.json").write_text(json.dumps(_stats_json(aggregate_stats(ep_stats))))
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(episodes),
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": FILES_PER_CHUNK,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": FPS,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": feats,
    }
    (meta / "info.json").write_text(json.dumps(info, indent=2))
    about = {  # beside info.json, whose unknown keys LeRobot 0.6 warns of
        "schema_version": SCHEMA_VERSION,
        "package_version": package_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "recordings": recordings,
        "skipped": skipped,
        "columns": COLUMNS,
        "transition": "tick t -> t+1 of one episode; the last tick is kept only as a "
        "terminal failure (gss.data.transitions)",
    }
    (root / GSS_INFO_PATH).write_text(json.dumps(about, indent=2))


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


def _legacy(info: dict[str, Any]) -> bool:
    """A dataset of the earlier layout: transition names as columns, a list of data files."""
    return "x" in info["features"]


def _parquet_files(root: Path, info: dict[str, Any]) -> list[Path]:
    """The data files: those info.json lists (earlier layout), else LeRobot's rule, every
    data/*/*.parquet in order (so episodes LeRobot appended are read too)."""
    if _legacy(info):
        return [root / f for f in info.get("data_files", [])]
    return sorted((root / "data").glob("*/*.parquet"))


def load_episodes(root: str | Path) -> pa.Table:
    """One row per episode: its row range and gss's properties (null for an episode that
    LeRobot added, or all missing where LeRobot wrote the dataset anew)."""
    root = Path(root)
    files = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    if not files:
        raise DatasetError(f"{root}: no meta/episodes parquet")
    try:
        parts = [
            pq.read_table(
                f, columns=[c for c in pq.read_schema(f).names if not c.startswith("stats/")]
            )
            for f in files
        ]
        table = pa.concat_tables(parts, promote_options="default")
        side = root / GSS_EPISODES_PATH
        props = pq.read_table(side) if side.exists() else None
    except (pa.ArrowInvalid, OSError) as err:
        raise DatasetError(f"{root}: unreadable episodes table ({err})") from None
    if props is None:
        return table
    at = pc.index_in(table.column("episode_index"), value_set=props.column("episode_index"))
    for name in props.column_names:
        if name not in table.column_names:
            table = table.append_column(name, props.column(name).take(at))
    return table


def _column(table: pa.Table, name: str, width: int | None, dtype: np.dtype) -> np.ndarray:
    col = table.column(name).combine_chunks()
    if width is None:
        return col.to_numpy(zero_copy_only=False).astype(dtype, copy=False)
    flat = col.values.to_numpy(zero_copy_only=False)
    return flat.astype(dtype, copy=False).reshape(len(col), width)


def load_dataset(root: str | Path) -> Transitions:
    """A dataset's transitions, for training (episode = episode_index, tick = frame_index), of
    either layout, and after LeRobot's edits (episodes deleted, split off, merged or appended)."""
    root = Path(root)
    info = read_info(root)
    feats = info["features"]
    paths = _parquet_files(root, info)
    missing = [str(p) for p in paths if not p.exists()]
    if missing or not paths:
        raise DatasetError(f"{root}: data files missing: {', '.join(missing) or 'none listed'}")
    try:
        table = pa.concat_tables([pq.read_table(p) for p in paths], promote_options="default")
    except (pa.ArrowInvalid, OSError) as err:
        raise DatasetError(f"{root}: unreadable data file ({err})") from None
    if table.num_rows != info["total_frames"]:
        raise DatasetError(f"{root}: {table.num_rows} rows, info.json says {info['total_frames']}")
    index = {"episode": "episode_index", "tick": "frame_index"}
    columns = {}
    for name in Transitions.__dataclass_fields__:
        col = index.get(name) or (name if _legacy(info) else feature_name(name))
        if col not in feats or col not in table.column_names:
            raise DatasetError(f"{root}: no '{col}' column (built by another version?)")
        ft = feats[col]
        width = ft["shape"][0]
        columns[name] = _column(table, col, width if width > 1 else None, np.dtype(ft["dtype"]))
    return Transitions(**columns)
