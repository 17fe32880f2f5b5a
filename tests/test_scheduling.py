"""Scheduling hints: the plant and the stabilizer keep a core each unless run.pin_cores is off,
and in real time run at a real-time priority where the OS allows it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from gss.cli import build_parser, main
from gss.run_config import RunConfig, load_config

TWO_CORES = hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) >= 2


def _hints_in_a_child(
    name: str, pin: bool, rt_priority: int = 0
) -> tuple[list[str], list[int], list[int], list[int]]:
    """apply_hints in a fresh process (it changes the process's own affinity and priority):
    what it applied, the cores before and after, the (policy, priority) after."""
    code = (
        "import json, os\n"
        "from gss.nodes.scheduling import apply_hints\n"
        "before = sorted(os.sched_getaffinity(0))\n"
        f"done = apply_hints({name!r}, {pin!r}, {rt_priority!r})\n"
        "policy = [os.sched_getscheduler(0), os.sched_getparam(0).sched_priority]\n"
        "print(json.dumps([done, before, sorted(os.sched_getaffinity(0)), policy]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    done, before, after, policy = json.loads(out.stdout.strip().splitlines()[-1])
    return done, before, after, policy


def _may_set_fifo() -> bool:
    """Whether this process may use SCHED_FIFO at all (root, CAP_SYS_NICE, an rtprio limit)."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


@pytest.mark.skipif(not TWO_CORES, reason="needs two cores")
@pytest.mark.parametrize(("name", "index"), [("plant", 0), ("stabilizer", 1)])
def test_plant_and_stabilizer_keep_a_core_each(name, index):
    done, before, after, _ = _hints_in_a_child(name, True)
    assert after == [before[index]] and f"core {before[index]}" in done


@pytest.mark.skipif(not TWO_CORES, reason="needs two cores")
@pytest.mark.parametrize("name", ["plant", "stabilizer", "platform"])
def test_without_pin_cores_the_os_places_them(name):
    done, before, after, _ = _hints_in_a_child(name, False)
    assert after == before and not any(h.startswith("core") for h in done)


@pytest.mark.parametrize("name", ["plant", "stabilizer"])
def test_real_time_priority_where_the_os_allows_it_and_quietly_not_where_not(name):
    done, _, _, (policy, priority) = _hints_in_a_child(name, False, 7)
    if _may_set_fifo():
        assert (policy, priority) == (os.SCHED_FIFO, 7) and "SCHED_FIFO 7" in done
    else:  # the normal scheduler, and no error
        assert policy == os.SCHED_OTHER and not any("FIFO" in h for h in done)
    done, _, _, (policy, _) = _hints_in_a_child(name, False, 0)
    assert policy == os.SCHED_OTHER and not any("FIFO" in h for h in done)


@pytest.mark.parametrize("name", ["recorder", "platform"])
def test_the_other_nodes_never_get_a_real_time_priority(name):
    done, _, _, (policy, _) = _hints_in_a_child(name, False, 7)
    assert policy == os.SCHED_OTHER and not any("FIFO" in h for h in done)


def test_a_real_time_launch_gives_the_plant_and_the_stabilizer_the_priority(tmp_path):
    """Over Zenoh, real time: each node's log says which hints it got; lock-step gets none."""
    fifo = _may_set_fifo()
    for mode in ("realtime", "lockstep"):
        out = tmp_path / mode
        argv = ["launch", "--mode", mode, "--duration", "0.1", "--out", str(out), "--no-progress"]
        assert main(argv) == 0
        logs = {n: (out / "logs" / f"{n}.log").read_text() for n in ("plant", "stabilizer")}
        for name, text in logs.items():
            has = "SCHED_FIFO 10" in text.splitlines()[0]
            assert has == (fifo and mode == "realtime"), (name, mode, text)


def test_rt_priority_defaults_on_is_checked_and_off_from_the_command_line(tmp_path):
    assert RunConfig().run.rt_priority == 10
    path = tmp_path / "run.toml"
    path.write_text("[run]\nrt_priority = 0\n")
    assert load_config(path).run.rt_priority == 0
    path.write_text("[run]\nrt_priority = 120\n")
    with pytest.raises(ValueError, match="rt_priority must be 0..99"):
        load_config(path)
    assert build_parser().parse_args(["launch", "--no-rt-priority"]).rt_priority == 0
    assert build_parser().parse_args(["launch"]).rt_priority is None  # (the file's value stands)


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
