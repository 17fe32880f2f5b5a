"""One key of a recording as arrays: what `load_recording` returns for `.npz` and `.rrd` alike."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Stream:
    """One key of a recording: a row per message, columns named by the schema."""

    ticks: np.ndarray
    sim_time: np.ndarray
    data: np.ndarray
    columns: list[str]

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    def field(self, name: str) -> np.ndarray:
        """All columns of a schema field, e.g. ``joint_pos`` -> (N, 12)."""
        idx = [i for i, c in enumerate(self.columns) if c == name or c.startswith(f"{name}.")]
        return self.data[:, idx]
