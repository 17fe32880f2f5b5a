"""A gss dataset through the real LeRobot: load, edit, recompute statistics, plot (slow; skipped
without LeRobot).

LeRobot pulls torch and pins numpy and rerun-sdk apart from gss, so it seldom shares gss's
environment. With both installed the test builds a dataset and runs `round_trip` on it; from a
separate LeRobot environment the same checks run on a dataset gss built:

    python tests/test_dataset_lerobot.py DATASET WORKDIR

`round_trip` imports nothing of gss, only LeRobot and what it brings.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

TASK = "stand on the moving platform"
INDEX = ("index", "episode_index", "task_index", "frame_index", "timestamp")


def _frames(ds, episode: int, n: int) -> list[dict]:
    """The first ``n`` frames of an episode as `add_frame` takes them (its features, no index)."""
    rows = ds.hf_dataset.filter(lambda e: e == episode, input_columns="episode_index")
    feats = {k: ft for k, ft in ds.features.items() if k not in INDEX}
    return [
        {
            **{
                k: np.asarray(rows[i][k], np.dtype(ft["dtype"])).reshape(ft["shape"])
                for k, ft in feats.items()
            },
            "task": TASK,
        }
        for i in range(n)
    ]


def _stats_agree(ds, data) -> float:
    """Statistics LeRobot recomputes from the parquet against those gss wrote: the largest
    difference in min, max, mean, std and count (quantiles are estimated differently)."""
    import pyarrow.compute as pc
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats

    feats = ds.meta.features

    def column(table, key):
        col = table.column(key)
        return col.to_numpy() if feats[key]["shape"] == (1,) else np.stack(col.to_numpy(False))

    episodes = [
        data.filter(pc.equal(data.column("episode_index"), e))
        for e in range(ds.meta.total_episodes)
    ]
    again = aggregate_stats(
        [compute_episode_stats({k: column(t, k) for k in feats}, feats) for t in episodes]
    )
    return max(
        float(np.max(np.abs(np.asarray(again[k][s], float) - ds.meta.stats[k][s])))
        for k in feats
        for s in ("min", "max", "mean", "std", "count")
    )


def round_trip(src: Path, work: Path) -> dict[str, object]:
    """Every LeRobot operation a dataset should survive, on a copy of ``src`` under ``work``;
    returns what each gave."""
    import pyarrow.parquet as pq
    import torch
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_tools import delete_episodes, split_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    try:  # LeRobot >= 0.5 moved it
        from lerobot.utils.feature_utils import dataset_to_policy_features
    except ImportError:
        from lerobot.datasets.utils import dataset_to_policy_features

    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    shutil.copytree(src, work / "ds")
    ds = LeRobotDataset("gss/ds", root=work / "ds")
    data = pq.read_table(sorted((work / "ds" / "data").glob("*/*.parquet"))[0])
    seen: dict[str, object] = {
        "episodes": ds.meta.total_episodes,
        "frames": len(ds),
        "task": ds[1]["task"],
        "task_index": ds.meta.get_task_index(TASK),
        "state_matches": bool(
            np.allclose(
                ds[1]["observation.state"].numpy(), data.column("observation.state")[1].as_py()
            )
        ),
        "batch": tuple(
            next(iter(torch.utils.data.DataLoader(ds, batch_size=8, shuffle=True)))[
                "observation.state"
            ].shape
        ),
        "policy_features": sorted(dataset_to_policy_features(ds.meta.features)),
        "stats_difference": _stats_agree(ds, data),
    }
    kept = delete_episodes(ds, episode_indices=[0], output_dir=work / "del", repo_id="gss/del")
    seen["after_delete"] = (kept.meta.total_episodes, kept[0]["task"])
    parts = split_dataset(ds, splits={"a": 0.5, "b": 0.5}, output_dir=work / "split")
    seen["split"] = sorted(p.meta.total_episodes for p in parts.values())
    aggregate_datasets(
        repo_ids=["gss/del", "gss/ds"],
        roots=[work / "del", work / "ds"],
        aggr_repo_id="gss/merged",
        aggr_root=work / "merged",
    )
    seen["merged"] = LeRobotDataset("gss/merged", root=work / "merged").meta.total_episodes
    frames = _frames(ds, 0, 10)
    if hasattr(LeRobotDataset, "resume"):  # LeRobot >= 0.5 opens datasets read-only
        ds = LeRobotDataset.resume("gss/ds", root=work / "ds")
    for frame in frames:
        ds.add_frame(frame)
    ds.save_episode()
    ds.finalize()
    grown = LeRobotDataset("gss/ds", root=work / "ds")
    seen["appended"] = (grown.meta.total_episodes, grown[len(grown) - 1]["task"])
    seen["plot"] = _plot(grown, work / "viz")
    return seen


def _plot(ds, out: Path) -> list[str]:
    """What LeRobot's viewer (lerobot-dataset-viz) writes of episode 0: its entity paths."""
    import rerun as rr
    from lerobot.scripts.lerobot_dataset_viz import visualize_dataset

    path = visualize_dataset(ds, episode_index=0, mode="local", save=True, output_dir=out)
    if hasattr(rr, "dataframe"):  # rerun < 0.30
        recording = rr.dataframe.load_recording(str(path))
        return sorted({c.entity_path for c in recording.schema().component_columns()})
    chunks = rr.chunk.RrdReader(path).stream()  # rerun 0.41 reads recordings chunk by chunk
    return sorted({c.entity_path for c in chunks if not c.is_static and c.num_rows})


def check(seen: dict[str, object], episodes: int) -> None:
    """What a gss dataset of ``episodes`` episodes must give in LeRobot."""
    assert seen["episodes"] == episodes and seen["task"] == TASK and seen["task_index"] == 0
    assert seen["state_matches"] and seen["batch"] == (8, 113)
    assert seen["policy_features"] == ["action", "observation.state"]
    assert seen["stats_difference"] < 1e-6
    assert seen["after_delete"] == (episodes - 1, TASK)
    assert sum(seen["split"]) == episodes
    assert seen["merged"] == 2 * episodes - 1
    assert seen["appended"] == (episodes + 1, TASK)
    plotted = set(seen["plot"])
    assert {"/next.reward", "/next.done", "/next.success"} <= plotted
    # LeRobot 0.4 plots one entity per dimension, 0.6 one multi-series entity per feature
    for vector, last in (("/action", "/action/0"), ("/state", "/state/112")):
        assert vector in plotted or last in plotted, vector


@pytest.mark.slow
def test_lerobot_loads_edits_and_plots_a_gss_dataset(tmp_path):
    pytest.importorskip("lerobot")
    from gss.data.dataset import build_dataset
    from gss.episode.run import run_episode
    from gss.episode.spec import EpisodeSpec

    for seed in (0, 1, 2, 3):
        run_episode(EpisodeSpec(seed=seed, duration=0.5, controller="TB2")).save(tmp_path / "r")
    build_dataset([tmp_path / "r"], tmp_path / "ds", progress=False)
    check(round_trip(tmp_path / "ds", tmp_path / "work"), 4)


if __name__ == "__main__":
    src = Path(sys.argv[1])
    seen = round_trip(src, Path(sys.argv[2]))
    import json

    episodes = json.loads((src / "meta" / "info.json").read_text())["total_episodes"]
    check(seen, episodes)
    for key, value in seen.items():
        print(f"{key:18} {value if key != 'plot' else f'{len(value)} entities'}")
