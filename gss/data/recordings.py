"""Where episodes are on disk: the one finder of recordings, and reading one back as streams."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from gss.recording.streams import Stream

RECORDING_SUFFIXES = (".rrd",)  # what datasets and training read: the recorder's rerun files


def recording_files(paths: Iterable[str | Path]) -> list[Path]:
    """The recordings named, and those under named folders (recursively, hidden files such as
    a writer's temporary file left out), in sorted order; FileNotFoundError names a path that
    does not exist, ValueError a named file that is not a recording."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(
                f
                for f in p.rglob("*")
                if f.suffix in RECORDING_SUFFIXES and not f.name.startswith(".")
            )
        elif not p.exists():
            raise FileNotFoundError(f"{p}: no such recording or folder")
        elif p.suffix in RECORDING_SUFFIXES:
            out.append(p)
        else:
            raise ValueError(f"{p}: not a recording ({', '.join(RECORDING_SUFFIXES)}) or a folder")
    return out


def load_recording(path: str | Path) -> dict[str, Stream]:
    """``{key: Stream}`` of an episode file: ``.rrd`` (the recorder's, or a saved run_episode)
    or ``.npz`` (gss.data.npz_episode)."""
    if Path(path).suffix == ".npz":
        from gss.data.npz_episode import read_npz_streams

        return read_npz_streams(path)
    from gss.recording.rrd_reader import load_streams

    return load_streams(path)
