"""Task functions for tests/test_runner.py (importable by spawned pool workers)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def run(arg: tuple[str, str]) -> dict:
    mode, marker = arg
    path = Path(marker)
    if mode == "crash":  # the worker process dies as in a segfault, every time
        os.kill(os.getpid(), signal.SIGKILL)
    if mode == "always":
        raise RuntimeError("this episode always raises")
    if mode == "once" and not path.exists():
        path.write_text("tried")
        raise RuntimeError("first attempt fails")
    with path.with_suffix(".runs").open("a") as fh:  # count real executions
        fh.write("x")
    return {"mode": mode}


def sleep(arg: str) -> dict:
    """Write this worker's pid into the folder `arg`, then take a long time."""
    import time

    Path(arg, f"{os.getpid()}.pid").write_text("")
    time.sleep(60)
    return {}
