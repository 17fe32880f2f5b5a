"""`gss dataset`: recordings to a LeRobot-v3-like parquet dataset of transitions, and back."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from gss.cli import main
from gss.control.actions import ACTION_NAMES
from gss.dataset import DatasetError, build_dataset, load_dataset, load_episodes
from gss.episode import EpisodeSpec, run_episode
from gss.estimation import VARIABLE_NAMES
from gss.launch import launch
from gss.learning.transitions import Transitions, build_transitions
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


def test_data_files_rotate_without_splitting_episodes(recordings, tmp_path):
    root, signals = recordings
    build_dataset([root], tmp_path / "ds", rows_per_file=150, progress=False)
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    # 200, 200, 101 and 200 rows: a file takes episodes until it holds 150 rows or more.
    assert len(list((tmp_path / "ds" / "data").glob("*/*.parquet"))) == 3
    files = [e["data/file_index"] for e in load_episodes(tmp_path / "ds").to_pylist()]
    assert files == [0, 1, 2, 2]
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
    from gss.learning.sources import load_transitions

    root, signals = recordings
    build_dataset([root / "one"], tmp_path / "ds", progress=False)
    _same(load_transitions([tmp_path / "ds"]), build_transitions(signals[:3]))
