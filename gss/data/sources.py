"""Training inputs: episode recordings (files or directories of them) or parquet datasets.

Every source becomes per-episode signal dicts with the one-process runner's names, and then one
`Transitions` (gss.data.transitions), so `gss train` does not care where data came from.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from gss.data.recordings import recording_files
from gss.data.transitions import TRANSITION_SIGNALS, Transitions, build_transitions


def is_dataset(path: str | Path) -> bool:
    """A folder holding ``meta/info.json`` (a dataset, of either layout, or LeRobot's own)."""
    return (Path(path) / "meta" / "info.json").is_file()


def read_signals(path: Path) -> dict[str, np.ndarray]:
    """One episode's per-tick signals; a file that cannot be read raises ValueError naming it."""
    from gss.recording import read_episode

    _, sig = read_episode(path)
    missing = [k for k in TRANSITION_SIGNALS if k not in sig]
    if missing:
        raise ValueError(f"{path}: recording lacks {missing}")
    return sig


def iter_signals(files: list[Path]) -> Iterator[dict[str, np.ndarray]]:
    for f in files:
        yield read_signals(f)


def load_transitions(paths: Iterable[str | Path]) -> Transitions:
    """Transitions from recordings, recording directories and/or dataset directories."""
    paths = [Path(p) for p in paths]
    datasets = [p for p in paths if is_dataset(p)]
    others = [p for p in paths if not is_dataset(p)]
    parts: list[Transitions] = []
    if datasets:
        from gss.data.dataset import load_dataset

        parts += [load_dataset(d) for d in datasets]
    if others:
        files = recording_files(others)
        if not files:
            raise ValueError(f"no recordings found under {', '.join(map(str, others))}")
        parts.append(build_transitions(iter_signals(files)))
    return concat(parts)


def concat(parts: list[Transitions]) -> Transitions:
    """Several transition sets as one, episode ids renumbered so none collide."""
    if len(parts) == 1:
        return parts[0]
    fields = {}
    base = 0
    eps = []
    for p in parts:
        eps.append(p.episode + base)
        base += p.n_episodes
    for name in Transitions.__dataclass_fields__:
        fields[name] = (
            np.concatenate(eps)
            if name == "episode"
            else np.concatenate([getattr(p, name) for p in parts])
        )
    return Transitions(**fields)


_SEED = re.compile(r"episode_(\d+)$")


def episode_seeds(paths: Iterable[str | Path]) -> list[int]:
    """The seeds of the episodes behind `paths` (file names `episode_<seed>`, datasets' episode
    tables), so a model can record what it was trained on and verification can avoid it."""
    seeds: set[int] = set()
    paths = [Path(p) for p in paths]
    for d in (p for p in paths if is_dataset(p)):
        from gss.data.dataset import load_episodes

        table = load_episodes(d)
        if "seed" in table.column_names:
            seeds.update(int(s) for s in table.column("seed").to_pylist() if s is not None)
    others = [p for p in paths if not is_dataset(p)]
    for f in recording_files(others) if others else []:
        seed = recording_seed(f)
        if seed is not None:
            seeds.add(seed)
    return sorted(seeds)


def recording_seed(path: str | Path) -> int | None:
    """The seed in a recording's file name (`episode_<seed>.rrd`), None if it names none."""
    m = _SEED.search(Path(path).stem)
    return int(m.group(1)) if m else None
