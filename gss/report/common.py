"""What every report figure hands back: its PNG, caption, source episodes and plotted data.

Figure functions return the arrays they drew so that tests (and the rerun views) use exactly
the plotted numbers, not a second computation of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from gss.report.rundir import EpisodeRef

DPI = 100


@dataclass
class FigureResult:
    kind: str  # which view writer renders it (gss.report.views)
    name: str  # file stem: figures/<name>.png, views/<name>.rrd
    title: str
    caption: str
    png: Path
    size: tuple[int, int]  # (width, height) in pixels
    data: dict[str, Any]
    episodes: list[EpisodeRef] = field(default_factory=list)
    view: Path | None = None


def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure outside pyplot (no global state; the Agg canvas renders it)."""
    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def save(fig: Figure, out_dir: Path, name: str) -> tuple[Path, tuple[int, int]]:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    fig.savefig(path, dpi=DPI)
    w, h = fig.get_size_inches() * DPI
    return path, (round(w), round(h))


def short(controller: str) -> str:
    """A plot label for a controller ('gss:long/path.npz?x' is still the learned stabilizer)."""
    return controller if len(controller) <= 10 else controller[:9] + "…"
