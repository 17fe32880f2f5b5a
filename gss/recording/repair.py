"""Check and repair `.rrd` files with rerun's own CLI (`rerun rrd verify` / `rrd optimize`).

A writer killed mid-episode leaves a file without its footer, possibly ending in half a block.
`rerun rrd optimize` reads every intact chunk and writes a complete file with a footer; we keep
the original beside it (``<name>.rrd.orig``) so a repair never loses bytes.
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

from gss.recording.viewer import rerun_command

TIMEOUT_S = 120.0


@dataclass
class Check:
    ok: bool
    output: str


def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*rerun_command(), *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        stdin=subprocess.DEVNULL,
    )


def verify(path: str | Path) -> Check:
    """`rerun rrd verify PATH`: known archetypes and component types, a footer, a manifest."""
    proc = _run(["rrd", "verify", str(path)])
    out = (proc.stdout + proc.stderr).strip()
    ok = proc.returncode == 0 and "verified without error" in out and "Error" not in out
    return Check(ok, out)


def repair(path: str | Path, keep_original: bool = True) -> Path:
    """Rewrite ``path`` from its intact chunks (with a footer); return the repaired file.

    Raises ValueError naming the file if rerun cannot recover anything from it.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording {path}")
    tmp = path.with_name(f".{path.stem}.repair.rrd")
    proc = _run(["rrd", "optimize", str(path), "-o", str(tmp)])
    if proc.returncode != 0 or not tmp.exists():
        tmp.unlink(missing_ok=True)
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        raise ValueError(
            f"{path}: cannot be repaired: {' '.join(tail) or 'rerun rrd optimize failed'}"
        )
    check = verify(tmp)
    if not check.ok:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"{path}: the repaired file does not verify: {check.output[-300:]}")
    if keep_original:
        os.replace(path, path.with_name(f"{path.name}.orig"))
    os.replace(tmp, path)
    return path
