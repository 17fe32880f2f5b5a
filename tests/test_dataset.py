"""`gss dataset`: recordings to a LeRobot-v3-like parquet dataset of transitions, and back."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from gss.cli import main
from gss.control.actions import ACTION_NAMES
from gss.cosim.launch import launch
from gss.data.dataset import TASK, DatasetError, build_dataset, load_dataset, load_episodes
from gss.data.transitions import Transitions, build_transitions
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.estimation import VARIABLE_NAMES
from gss.recording.rrd_reader import read_episode
from gss.recording.rrd_writer import write_signals
from gss.run_config import RunConfig
from robot_io.robot_model import JOINT_NAMES


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> tuple[Path, list[dict]]:
    """Three run_episode recordings (one ends in a failure) and one recorder-node recording."""
    root = tmp_path_factory.mktemp("recs")
    signals = []
    for seed, controller in ((0, "TB2"), (1, "fixed")):
        res = run_episode(EpisodeSpec(seed=seed, duration=1.0, controller=controller))
        res.save(root / "one")
        signals.append(res.signals)
    res = run_episode(EpisodeSpec(seed=2, duration=0.5, controller="TB2"))
    fell = {k: v.copy() for k, v in res.signals.items()}
    fell["failed"][-1] = True  # as if it fell on its last tick: a terminal transition
    fell["reward"][-1] = -100.0
    summary = {**res.summary(), "success": False, "failure_time": 0.5, "failure_reason": "torso"}
    write_signals(root / "one" / "episode_000002.rrd", fell, summary)
    signals.append(fell)
    cfg = RunConfig().with_values(
        run__bus="inprocess",
        run__out=str(root / "two"),
        episode__duration=1.0,
        episode__controller="TB2",
        episode__seed=7,
    )
    signals.append(read_episode(launch(cfg).recording)[1])
    return root, signals


def _checksums(root: Path) -> dict[str, str]:
    """Every file under ``root`` (or ``root`` itself) by its sha256, to show nothing changed."""
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def _same(a: Transitions, b: Transitions) -> None:
    for name in Transitions.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x, y), name


def test_parquet_rows_are_the_transitions_and_metadata_survives(recordings, tmp_path):
    root, signals = recordings
    out = tmp_path / "ds"
    result = build_dataset([root], out, progress=False)
    ref = build_transitions(signals)
    assert result.episodes == 4 and result.transitions == len(ref)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["fps"] == 200 and info["codebase_version"] == "v3.0"
    assert info["total_frames"] == len(ref) and info["total_episodes"] == 4
    feats = info["features"]
    state = feats["observation.state"]
    assert state["names"] == list(VARIABLE_NAMES) and state["shape"] == [113]
    assert feats["next.observation.state"]["names"] == list(VARIABLE_NAMES)
    assert feats["gss.active"]["names"] == list(ACTION_NAMES)
    assert feats["gss.active"]["dtype"] == "int8"
    assert feats["action"]["names"] == list(JOINT_NAMES) and feats["action"]["shape"] == [12]
    table = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert table.num_rows == len(ref) and table.column_names == list(feats)
    assert np.array_equal(table.column("index").to_numpy(), np.arange(len(ref)))
    frames = table.column("frame_index").to_numpy()
    np.testing.assert_allclose(table.column("timestamp").to_numpy(), frames * 0.005, atol=1e-5)
    done = table.column("next.done").to_numpy(zero_copy_only=False)
    success = table.column("next.success").to_numpy(zero_copy_only=False)
    last = np.r_[ref.episode[1:] != ref.episode[:-1], True]
    assert np.array_equal(done, ref.terminal)
    assert np.array_equal(success, last & ~np.isin(ref.episode, [2]))  # episode 2 fell
    episodes = load_episodes(out).to_pylist()
    assert [e["controller"] for e in episodes] == ["TB2", "fixed", "TB2", "TB2"]
    assert [e["seed"] for e in episodes] == [0, 1, 2, 7]
    assert [e["success"] for e in episodes] == [True, True, False, True]
    assert episodes[2]["failure_reason"] == "torso" and episodes[2]["failure_time"] == 0.5
    assert [e["source"] for e in episodes] == ["run_episode"] * 3 + ["recorder"]
    assert all(e["package_version"] for e in episodes)
    assert [e["length"] for e in episodes] == [np.sum(ref.episode == i) for i in range(4)]
    assert episodes[3]["dataset_to_index"] == len(ref)
    loaded = load_dataset(out)
    _same(loaded, ref)
    assert loaded.terminal.sum() == 1 and loaded.reward[loaded.terminal][0] == -100.0
    stats = json.loads((out / "meta" / "stats.json").read_text())
    x = stats["observation.state"]
    np.testing.assert_allclose(x["mean"], ref.x.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(x["std"], ref.x.std(axis=0), rtol=1e-6, atol=1e-9)
    assert x["min"] == ref.x.min(axis=0).tolist() and x["count"] == [len(ref)]


def test_data_files_rotate_without_splitting_episodes(recordings, tmp_path, monkeypatch):
    import gss.data.dataset

    root, signals = recordings
    monkeypatch.setattr(gss.data.dataset, "EPISODES_PER_FILE", 3)
    build_dataset([root], tmp_path / "ds", rows_per_file=150, progress=False)
    # 200, 200, 101 and 200 rows: a file takes episodes until it holds 150 rows or more.
    assert len(list((tmp_path / "ds" / "data").glob("*/*.parquet"))) == 3
    episodes = load_episodes(tmp_path / "ds").to_pylist()
    assert [e["data/file_index"] for e in episodes] == [0, 1, 2, 2]
    # and the episodes table takes 3 rows to a file
    assert [e["meta/episodes/file_index"] for e in episodes] == [0, 0, 0, 1]
    assert [e["seed"] for e in episodes] == [0, 1, 2, 7]
    assert len(list((tmp_path / "ds" / "meta" / "episodes").glob("*/*.parquet"))) == 2
    _same(load_dataset(tmp_path / "ds"), build_transitions(signals))


def test_a_truncated_recording_is_a_clear_error_and_nothing_is_lost(recordings, tmp_path):
    root, _ = recordings
    src = tmp_path / "src"
    src.mkdir()
    good = root / "one" / "episode_000000.rrd"
    (src / "a.rrd").write_bytes(good.read_bytes())
    out = tmp_path / "ds"
    build_dataset([src], out, progress=False)  # the dataset a bad rebuild must not lose
    before = _checksums(out)
    data = (root / "one" / "episode_000001.rrd").read_bytes()
    (src / "b.rrd").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="already holds a dataset"):
        build_dataset([src], out, progress=False)
    with pytest.raises(DatasetError, match=r"b\.rrd"):
        build_dataset([src], out, overwrite=True, progress=False)
    assert _checksums(out) == before  # the old output is untouched
    assert (src / "b.rrd").read_bytes() == data[: len(data) // 2]  # and so is the input
    assert not list(tmp_path.glob(".ds.tmp-*"))
    skipped = build_dataset([src], tmp_path / "skip", skip_bad=True, progress=False)
    assert skipped.episodes == 1 and "b.rrd" in skipped.skipped[0]
    repaired = build_dataset([src], out, overwrite=True, repair=True, progress=False)
    assert repaired.episodes == 2 and (src / "b.rrd.orig").exists()
    assert _checksums(out) != before


def test_the_command_line(recordings, tmp_path, capsys):
    root, signals = recordings
    out = tmp_path / "ds"
    assert main(["dataset", str(root / "one"), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert f"{len(build_transitions(signals[:3]))} transitions" in text and "episodes  3" in text
    assert main(["dataset", str(root / "one"), "--out", str(out), "--no-progress"]) == 2
    assert "use --overwrite" in capsys.readouterr().err
    assert main(["dataset", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2
    with pytest.raises(DatasetError, match="not a dataset"):
        load_dataset(tmp_path)


def test_gss_train_sources_read_datasets_and_recordings(recordings, tmp_path):
    from gss.data.sources import load_transitions

    root, signals = recordings
    build_dataset([root / "one"], tmp_path / "ds", progress=False)
    _same(load_transitions([tmp_path / "ds"]), build_transitions(signals[:3]))


# LeRobot v3's rules, checked without LeRobot (lerobot/datasets/utils.py, lerobot_dataset.py).
LEROBOT_INFO_KEYS = {
    "codebase_version",
    "robot_type",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "fps",
    "splits",
    "data_path",
    "video_path",
    "features",
}
LEROBOT_INDEX = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
STATS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")


def _stat_type(dtype: str, stat: str) -> pa.DataType:
    """The list element type LeRobot's episodes table has for one statistic (it writes them
    through Python numbers: min and max keep the feature's kind, the rest are float64)."""
    if stat == "count":
        return pa.int64()
    if stat in ("min", "max"):
        return {"bool": pa.bool_(), "int8": pa.int64(), "int64": pa.int64()}.get(
            dtype, pa.float64()
        )
    return pa.float64()


def test_the_layout_follows_lerobot_v3(recordings, tmp_path):
    root, signals = recordings
    out = tmp_path / "ds"
    build_dataset([root], out, progress=False)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert set(info) == LEROBOT_INFO_KEYS and info["video_path"] is None  # no unknown keys
    about = json.loads((out / "meta" / "gss" / "info.json").read_text())
    assert about["columns"]["ddtheta"] == "action" and about["recordings"] == 4
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    feats = info["features"]
    assert {k: feats[k]["dtype"] for k in LEROBOT_INDEX} == LEROBOT_INDEX
    assert all(set(ft) == {"dtype", "shape", "names"} and "/" not in k for k, ft in feats.items())
    # what LeRobot's policies and viewer read; everything else under names they skip
    lerobot_names = {"observation.state", "action", "next.reward", "next.done", "next.success"}
    assert [k for k in feats if k.startswith(("observation", "action"))] == [
        "observation.state",
        "action",
    ]
    assert set(feats) - lerobot_names - set(LEROBOT_INDEX) == {
        "next.observation.state",
        "gss.active",
        "gss.level",
        "gss.q",
        "gss.stance",
    }
    # the data columns as LeRobot's hf features read them: scalars, or fixed-size lists
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    arrow = {"float64": pa.float64(), "float32": pa.float32(), "int8": pa.int8()}
    arrow |= {"int64": pa.int64(), "bool": pa.bool_()}
    for name, ft in feats.items():
        typ, width = arrow[ft["dtype"]], ft["shape"][0]
        assert data.schema.field(name).type == (pa.list_(typ, width) if width > 1 else typ), name
    # tasks: a pandas frame indexed by the task string
    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["task"]
    assert tasks.column("task").to_pylist() == [TASK] and tasks.column(
        "task_index"
    ).to_pylist() == [0]
    # the episodes table: exactly LeRobot's columns, in its order, of its types
    episodes = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    assert episodes.column_names == [
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        *(f"stats/{k}/{s}" for k in feats for s in STATS),
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
    ]
    assert episodes.column("tasks").to_pylist() == [[TASK]] * 4
    for k, ft in feats.items():
        for s in STATS:
            col = episodes.column(f"stats/{k}/{s}")
            assert col.type == pa.list_(_stat_type(ft["dtype"], s)), (k, s)
            widths = pc.list_value_length(col).to_pylist()
            assert widths == [1 if s == "count" else ft["shape"][0]] * 4, (k, s)
    # per-episode statistics are those of the episode's rows
    ref = build_transitions(signals)
    first = ref.x[ref.episode == 0]
    row = {c: episodes.column(c)[0].as_py() for c in episodes.column_names}
    np.testing.assert_allclose(row["stats/observation.state/mean"], first.mean(0), rtol=1e-12)
    np.testing.assert_allclose(
        row["stats/observation.state/q10"], np.quantile(first, 0.1, axis=0), rtol=1e-12
    )
    assert row["stats/observation.state/count"] == [len(first)]
    assert row["stats/frame_index/max"] == [len(first) - 1]
    # global statistics: every feature, index ones too, with LeRobot's quantiles
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert set(stats) == set(feats)
    assert all(set(s) == set(STATS) and s["count"] == [len(ref)] for s in stats.values())
    # gss's own properties live beside, in a table LeRobot does not read
    props = pq.read_table(out / "meta" / "gss" / "episodes.parquet")
    assert props.column("episode_index").to_pylist() == [0, 1, 2, 3]
    assert {"controller", "seed", "success", "failure_reason", "source"} <= set(props.column_names)


def _write_earlier_layout(root: Path, t: Transitions, seeds: list[int]) -> None:
    """A dataset as gss wrote it before LeRobot's names: the transition names as columns, the
    data files listed in info.json, the properties in the episodes table."""
    names = {"episode": "episode_index", "tick": "frame_index"}
    cols = {names.get(k, k): getattr(t, k) for k in Transitions.__dataclass_fields__}
    cols["timestamp"] = t.tick * 0.005
    cols["index"] = np.arange(len(t))
    arrays = {
        k: pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), v.shape[1])
        if v.ndim == 2
        else pa.array(v)
        for k, v in cols.items()
    }
    feats = {
        k: {"dtype": v.dtype.name, "shape": [v.shape[1] if v.ndim == 2 else 1], "names": None}
        for k, v in cols.items()
    }
    (root / "data" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(arrays), root / "data" / "chunk-000" / "file-000.parquet")
    ends = np.cumsum(np.bincount(t.episode))
    pq.write_table(
        pa.table(
            {
                "episode_index": np.arange(len(seeds)),
                "length": np.diff(ends, prepend=0),
                "dataset_from_index": ends - np.diff(ends, prepend=0),
                "dataset_to_index": ends,
                "data/chunk_index": np.zeros(len(seeds), np.int64),
                "data/file_index": np.zeros(len(seeds), np.int64),
                "controller": ["TB2"] * len(seeds),
                "seed": seeds,
            }
        ),
        root / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
    )
    info = {
        "codebase_version": "v3.0",
        "fps": 200,
        "total_episodes": len(seeds),
        "total_frames": len(t),
        "data_files": ["data/chunk-000/file-000.parquet"],
        "features": feats,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))


def test_datasets_of_the_earlier_layout_are_still_read(recordings, tmp_path):
    from gss.data.sources import episode_seeds, load_transitions

    root, signals = recordings
    ref = build_transitions(signals[:2])
    old, new = tmp_path / "old", tmp_path / "new"
    _write_earlier_layout(old, ref, [0, 1])
    _same(load_dataset(old), ref)
    assert load_episodes(old).column("seed").to_pylist() == [0, 1]
    build_dataset([root / "one"], new, progress=False)
    # `gss train` reads both layouts, also side by side
    _same(load_transitions([old, new]), build_transitions(signals[:2] + signals[:3]))
    assert episode_seeds([old, new]) == [0, 1, 2]


@pytest.mark.parametrize("case", ["file", "under_a_file", "not_a_dataset"])
def test_out_never_loses_what_is_there(recordings, tmp_path, capsys, case):
    """`--out` a file, a path under a file, or (with --overwrite) a folder that is not a
    dataset: exit 2 with one line naming it, and every file, inputs included, unchanged."""
    root, _ = recordings
    mine = tmp_path / "mine"
    if case == "not_a_dataset":
        mine.mkdir()
        (mine / "notes.txt").write_text("keep me")
        out, needle = mine, "not a dataset"
    else:
        mine.write_text("keep me")
        out, needle = (mine if case == "file" else mine / "ds"), "is a file"
    before = {**_checksums(mine), **_checksums(root)}
    code = main(["dataset", str(root / "one"), "--out", str(out), "--overwrite", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and str(mine) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert {**_checksums(mine), **_checksums(root)} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no leftovers either


def test_overwrite_replaces_a_dataset(recordings, tmp_path, capsys):
    root, signals = recordings
    out = tmp_path / "ds"
    args = ["dataset", str(root / "one"), "--out", str(out), "--no-progress"]
    assert main(args) == 0
    (out / "meta" / "stale.txt").write_text("from before")
    assert main([*args, "--overwrite"]) == 0
    assert not (out / "meta" / "stale.txt").exists()
    _same(load_dataset(out), build_transitions(signals[:3]))
