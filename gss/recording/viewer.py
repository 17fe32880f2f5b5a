"""The `rerun` viewer's command lines: open a recording with its layout, or host a live viewer.

The binary ships in the rerun-sdk wheel next to this interpreter. The viewer cannot render on a
headless machine, so callers (and tests) can ask for the command line without running it.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from urllib.parse import urlparse

from gss.recording import layout as L

DEFAULT_PORT = 9876
HOST = "127.0.0.1"  # the viewer's gRPC server: loopback only, as Zenoh (docs/design.md#transport)


def rerun_command() -> list[str]:
    """The `rerun` binary itself (the wheel's ``rerun_cli/rerun``, not the Python wrapper that
    runs it as a child: signals and time-outs must reach the real process), else ``rerun``."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return [override]
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.exists():
            return [str(binary)]
    except ImportError:
        pass
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun_cli"]


def grpc_url(port: int = DEFAULT_PORT, host: str = HOST) -> str:
    return f"rerun+http://{host}:{port}/proxy"


def has_blueprint(path: Path) -> bool:
    import rerun as rr

    try:
        return bool(rr.chunk.RrdReader(path).blueprints())
    except (RuntimeError, OSError):
        return False


def blueprint_file(directory: Path | None = None) -> Path:
    """The default layout as an `.rbl` (for files that carry none, e.g. older recordings)."""
    from gss.recording.blueprint import default_blueprint

    directory = directory or Path(tempfile.gettempdir())
    path = directory / "gss-default.rbl"
    default_blueprint().save(L.APP_ID, path)
    return path


def view_command(paths: Sequence[Path], port: int | None = None) -> list[str]:
    """`rerun FILE...` plus the default `.rbl` if a file lacks a blueprint of its own."""
    argv = [*rerun_command(), *map(str, paths)]
    if not all(has_blueprint(Path(p)) for p in paths):
        argv.append(str(blueprint_file()))
    if port is not None:
        argv += ["--port", str(port)]
    return argv


def live_command(port: int = DEFAULT_PORT) -> list[str]:
    """A viewer that hosts the gRPC proxy the recorder streams into."""
    return [*rerun_command(), "--port", str(port), "--bind", HOST, "--expect-data-soon"]


def reachable(url: str, timeout: float = 0.5) -> bool:
    """Whether something listens at a viewer URL (rerun blocks ~5 s on a dead one)."""
    u = urlparse(url)
    try:
        with socket.create_connection((u.hostname or HOST, u.port or DEFAULT_PORT), timeout):
            return True
    except OSError:
        return False


def wait_reachable(url: str, timeout: float = 10.0) -> bool:
    """Wait for a just-started viewer to listen."""
    deadline = time.monotonic() + timeout
    while not reachable(url):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


Popen = Callable[..., subprocess.Popen]
EARLY_EXIT_S = 1.5  # s a just-started viewer has to fail (no GPU, no window system) before we go


def no_display() -> str | None:
    """Why the native viewer cannot open a window here (Linux without X11 or Wayland), if so."""
    if not sys.platform.startswith("linux"):
        return None
    if any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        return None
    return "no display for the rerun viewer (DISPLAY and WAYLAND_DISPLAY are unset)"


def alternatives(paths: Sequence[Path]) -> str:
    """What to do instead of the native viewer: the browser viewer, or just the command."""
    files = " ".join(map(str, paths))
    return (
        f"try `{' '.join(rerun_command())} --web-viewer {files}` and open the URL it prints, "
        "or `gss view --dry-run` for the command to run where there is a display"
    )


def exited_early(proc: subprocess.Popen, wait_s: float = EARLY_EXIT_S) -> int | None:
    """The viewer's exit code if it quit (failed) within ``wait_s``; None while it runs."""
    try:
        code = proc.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        return None
    return code if code != 0 else None


def spawn(argv: list[str], popen: Popen = subprocess.Popen) -> subprocess.Popen:
    """Start the viewer detached from our terminal's signals; it outlives the command."""
    return popen(argv, stdin=subprocess.DEVNULL, start_new_session=True)
