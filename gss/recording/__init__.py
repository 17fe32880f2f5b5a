"""Rerun recordings: one `.rrd` per episode, read back bit-exact, repaired, viewed.

See docs/recordings.md.

`layout` names every entity and timeline once; `rrd_writer` logs schema messages in column
blocks plus the 3D scene (`robot_view`) and the default viewer layout (`blueprint`);
`rrd_reader` turns a file back into per-key streams or run_episode-style signals; `repair`
rewrites a file whose writer was killed; `viewer` builds the `rerun` command lines.
The names below load on first use, so importing the package does not import rerun.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_LAZY = {
    "RecordingError": "gss.recording.rrd_reader",
    "load_streams": "gss.recording.rrd_reader",
    "read_episode": "gss.recording.rrd_reader",
    "RrdEpisodeWriter": "gss.recording.rrd_writer",
    "write_signals": "gss.recording.rrd_writer",
    "repair": "gss.recording.repair",
    "verify": "gss.recording.repair",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
