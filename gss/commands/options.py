"""Command-line options that several commands share, defined once."""

from __future__ import annotations

import argparse

from gss.timeline import COMMAND_DELAY, COMMAND_DELAYS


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
