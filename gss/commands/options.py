"""Command-line options that several commands share, defined once."""

from __future__ import annotations

import argparse
import os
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
    """Check the folder a command writes into before any work, creating nothing: a file in its
    place, or a file where one of its parents goes, is a one-line error rather than a failure
    after the episodes ran."""
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{option} {path} is a file; it names a folder")
        return path
    ancestor = next(p for p in path.absolute().parents if p.exists())
    if not ancestor.is_dir():
        raise ValueError(f"cannot create {option} {path}: {ancestor} is a file")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValueError(f"cannot create {option} {path}: {ancestor} is not writable")
    return path


def output_file(path: Path, option: str = "--out", suffixes: tuple[str, ...] = ()) -> Path:
    """Check where a command writes one file before any work, creating nothing: not a folder,
    with one of `suffixes` where the writer picks its format by the name, and its folder one
    that can be made."""
    if path.is_dir():
        raise ValueError(f"{option} {path} is a folder; it names a file")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path} needs one of the file endings {', '.join(suffixes)}")
    output_folder(path.parent, f"the folder of {option}")
    return path
