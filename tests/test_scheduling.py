"""Scheduling hints: the plant and the stabilizer keep a core each unless run.pin_cores is off."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from gss.cli import build_parser, main
from gss.run_config import RunConfig, load_config

TWO_CORES = hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) >= 2


def _hints_in_a_child(name: str, pin: bool) -> tuple[list[str], list[int], list[int]]:
    """apply_hints in a fresh process (it changes the process's own affinity and priority)."""
    code = (
        "import json, os\n"
        "from gss.nodes.scheduling import apply_hints\n"
        "before = sorted(os.sched_getaffinity(0))\n"
        f"done = apply_hints({name!r}, {pin!r})\n"
        "print(json.dumps([done, before, sorted(os.sched_getaffinity(0))]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    done, before, after = json.loads(out.stdout.strip().splitlines()[-1])
    return done, before, after


@pytest.mark.skipif(not TWO_CORES, reason="needs two cores")
@pytest.mark.parametrize(("name", "index"), [("plant", 0), ("stabilizer", 1)])
def test_plant_and_stabilizer_keep_a_core_each(name, index):
    done, before, after = _hints_in_a_child(name, True)
    assert after == [before[index]] and f"core {before[index]}" in done


@pytest.mark.skipif(not TWO_CORES, reason="needs two cores")
@pytest.mark.parametrize("name", ["plant", "stabilizer", "platform"])
def test_without_pin_cores_the_os_places_them(name):
    done, before, after = _hints_in_a_child(name, False)
    assert after == before and not any(h.startswith("core") for h in done)


def test_pin_cores_is_on_by_default_and_off_from_the_file_or_the_command_line(tmp_path):
    assert RunConfig().run.pin_cores is True
    path = tmp_path / "run.toml"
    path.write_text("[run]\npin_cores = false\n")
    assert load_config(path).run.pin_cores is False
    args = build_parser().parse_args(["launch", "--no-pin-cores"])
    assert args.pin_cores is False
    assert build_parser().parse_args(["launch"]).pin_cores is None  # (the file's value stands)
    out = tmp_path / "run"
    argv = ["launch", "--bus", "inprocess", "--duration", "0.05", "--out", str(out)]
    assert main([*argv, "--no-pin-cores", "--no-progress"]) == 0
    summary = json.loads((out / "episode_000000.json").read_text())
    assert summary["config"]["run"]["pin_cores"] is False
