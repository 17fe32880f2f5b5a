"""Command-line options that several commands share, defined once."""

from __future__ import annotations

import argparse
from pathlib import Path

from gss.timeline import COMMAND_DELAY, COMMAND_DELAYS

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")  # what a figure's --out may end in


def add_command_delay(p: argparse.ArgumentParser, default: int | None = COMMAND_DELAY) -> None:
    """``--command-delay``: ticks from a command's sensors to the step it drives (None: leave
    the configuration's value)."""
    p.add_argument(
        "--command-delay",
        type=int,
        choices=COMMAND_DELAYS,
        default=default,
        help=f"ticks from a command's sensors to the step it drives (default {COMMAND_DELAY}; "
        "docs/timing.md)",
    )


def output_folder(path: Path, option: str = "--out") -> Path:
    """Make the folder a command writes into before any work, so that a file in its place or a
    folder that cannot be made is a one-line error, not a failure after the episodes ran."""
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path} is a file; it names a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create {option} {path}: {err.strerror or err}") from None
    return path


def output_file(path: Path, option: str = "--out", suffixes: tuple[str, ...] = ()) -> Path:
    """Check where a command writes one file before any work: not a folder, with one of
    `suffixes` where the writer picks its format by the name, and its folder made."""
    if path.is_dir():
        raise ValueError(f"{option} {path} is a folder; it names a file")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path} needs one of the file endings {', '.join(suffixes)}")
    output_folder(path.parent, f"the folder of {option}")
    return path
