"""`gss launch` with four real node processes over Zenoh on 127.0.0.1.

Every launcher is started through the ``launcher`` fixture, which also follows the launcher's
children (the nodes) through /proc while the test runs, kills whatever is left by pid at the end
and fails the test if any process it saw is still running.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gss import schema
from gss.cosim.launch import launch
from gss.data.recordings import load_recording
from gss.learning.model import default_model_path
from gss.nodes import NODE_NAMES, PLANT_STATUS_KEY
from gss.run_config import RunConfig
from gss.schema import COMMAND, HEADER, PLATFORM, SENSORS, STATUS, TRUTH, encode
from gss.transport.zenoh_bus import ZenohBus, free_ports, loopback_endpoint

GSS = Path(sys.executable).with_name("gss")
START_TIMEOUT = 30.0


def _proc_stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, start time) of a process, or None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return fields[0], int(fields[1]), int(fields[19])


def _running(pid: int, start: int | None = None) -> bool:
    st = _proc_stat(pid)
    return st is not None and st[0] != "Z" and (start is None or st[2] == start)


def _children(pid: int) -> dict[int, int]:
    """Live children of ``pid`` with their start times (Linux /proc/<pid>/task/*/children)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids = (task / "children").read_text().split()
        except OSError:
            continue
        for kid in map(int, kids):
            st = _proc_stat(kid)
            if st is not None and st[0] != "Z":
                out[kid] = st[2]
    return out


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


class Launcher:
    """One ``gss launch`` process and the node processes it started."""

    def __init__(self, proc: subprocess.Popen, out: Path, stdout: Path, stderr: Path) -> None:
        self.proc, self.out, self._stdout, self._stderr = proc, out, stdout, stderr
        self.seen: dict[int, int] = {}  # pid -> start time of every child ever seen

    def scan(self) -> None:
        if _running(self.proc.pid):
            self.seen.update(_children(self.proc.pid))

    def node_pid(self, name: str, timeout: float = START_TIMEOUT) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.scan()
            for pid in list(self.seen):
                argv = _cmdline(pid)
                if "node" in argv and argv[argv.index("node") + 1 :][:1] == [name]:
                    return pid
            time.sleep(0.02)
        raise AssertionError(f"no process for node {name}")

    def wait(self, timeout: float = 60.0) -> int:
        return self.proc.wait(timeout=timeout)

    @property
    def stdout(self) -> str:
        return self._stdout.read_text()

    @property
    def stderr(self) -> str:
        return self._stderr.read_text()

    def summary(self) -> dict:
        return json.loads(next(self.out.glob("episode_*.json")).read_text())

    def recording(self) -> dict:
        return load_recording(next(self.out.glob("episode_*.rrd")))


@pytest.fixture
def launcher(tmp_path):
    started: list[Launcher] = []
    stop = threading.Event()

    def follow() -> None:  # keeps the process tree while the launchers live
        while not stop.wait(0.05):
            for la in started:
                la.scan()

    watcher = threading.Thread(target=follow, daemon=True)
    watcher.start()

    def start(*args: str, out: Path | None = None) -> Launcher:
        out = out or tmp_path / f"run{len(started)}"
        stdout, stderr = (
            tmp_path / f"launch{len(started)}.out",
            tmp_path / f"launch{len(started)}.err",
        )
        with open(stdout, "w") as o, open(stderr, "w") as e:
            proc = subprocess.Popen(
                [sys.executable, str(GSS), "launch", "--out", str(out), "--no-progress", *args],
                stdout=o,
                stderr=e,
                stdin=subprocess.DEVNULL,
            )
        la = Launcher(proc, out, stdout, stderr)
        started.append(la)
        return la

    try:
        yield start
    finally:
        stop.set()
        watcher.join()
        leftovers = []
        for la in started:
            if la.proc.poll() is None:
                os.kill(la.proc.pid, signal.SIGKILL)
                leftovers.append(la.proc.pid)
            la.proc.wait(timeout=10)
            deadline = time.monotonic() + 3.0
            while any(_running(p, s) for p, s in la.seen.items()) and time.monotonic() < deadline:
                time.sleep(0.02)
            for pid, st in la.seen.items():
                if _running(pid, st):
                    leftovers.append(pid)
                    os.kill(pid, signal.SIGKILL)
            print(f"--- launcher {la.proc.pid} rc={la.proc.returncode}\n{la.stdout}\n{la.stderr}")
            for log in sorted((la.out / "logs").glob("*.log")):
                print(f"--- {log.name}\n{log.read_text()[-2000:]}")
        assert not leftovers, f"processes left running: {leftovers}"


def _wait_until(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _recorded_ticks(out: Path) -> int:
    try:
        return int(load_recording(out / "episode_000000.rrd")[SENSORS.key].ticks.size)
    except (OSError, KeyError, ValueError):
        return 0


def test_same_seed_is_bit_identical_in_process_and_over_zenoh(launcher, tmp_path):
    args = ["--seed", "11", "--duration", "2.5", "--impact", "platform", "--preset", "table9-row3"]
    zenoh_run = launcher(*args)
    cfg = RunConfig().with_values(
        episode__seed=11,
        episode__duration=2.5,
        episode__impact="platform",
        episode__preset="table9-row3",
        run__bus="inprocess",
        run__out=str(tmp_path / "inprocess"),
    )
    local = launch(cfg)
    assert zenoh_run.wait() == 0, zenoh_run.stderr
    a, b = load_recording(local.recording), zenoh_run.recording()
    for key in (SENSORS.key, COMMAND.key, PLATFORM.key, TRUTH.key):
        assert a[key].ticks.size == (502 if key == PLATFORM.key else 501), key
        assert a[key].ticks.tobytes() == b[key].ticks.tobytes(), key
        assert a[key].sim_time.tobytes() == b[key].sim_time.tobytes(), key
        assert a[key].data.tobytes() == b[key].data.tobytes(), key
    summary = zenoh_run.summary()
    assert summary["bus"] == "zenoh" and summary["success"] is True and summary["ticks"] == 500
    out = zenoh_run.stdout
    assert "recording" in out and "stood" in out and "ticks/s" in out and "late" in out
    # each process's CPU per tick over the run, from the nodes' own exit lines
    cpu = re.search(
        r"cpu +ms per tick plant ([\d.]+), stabilizer ([\d.]+), recorder ([\d.]+), "
        r"platform ([\d.]+), launcher ([\d.]+); ([\d.]+) ms on \d+ cores?\n",
        out,
    )
    assert cpu is not None, out
    parts = [float(v) for v in cpu.groups()]
    assert all(v > 0 for v in parts[:4]) and parts[5] == pytest.approx(sum(parts[:5]), abs=0.035)
    assert set(local.cpu_ms) == {"in-process"} and local.cpu_ms["in-process"] > 0


def test_killing_the_stabilizer_stops_the_plant_within_a_second(launcher):
    run = launcher("--duration", "60")
    stabilizer, plant = run.node_pid("stabilizer"), run.node_pid("plant")
    assert "gss" in " ".join(_cmdline(plant)) and "node" in _cmdline(plant)
    _wait_until(lambda: _recorded_ticks(run.out) > 50, START_TIMEOUT, "the episode to run")
    t0 = time.monotonic()
    os.kill(stabilizer, signal.SIGKILL)
    _wait_until(lambda: not _running(plant), 1.0, "the plant to stop")
    stopped = time.monotonic() - t0
    print(f"plant stopped {stopped * 1e3:.0f} ms after the stabilizer was killed")
    assert run.wait(timeout=5) == 1
    assert "stabilizer" in run.stderr and "died" in run.stderr
    summary = run.summary()
    assert "stabilizer lost" in summary["aborted"] and summary["success"] is None
    rec = run.recording()
    ticks = rec[SENSORS.key].ticks
    assert ticks.size > 50 and np.array_equal(ticks, np.arange(ticks.size))
    assert "ABORTED" in run.stdout


def _bad_payloads(spec: schema.MessageSpec) -> list[bytes]:
    good = encode(spec, 7, 0.035, spec.zeros())
    header = HEADER.pack(schema.MAGIC, schema.SCHEMA_VERSION + 1, spec.type_id, 0, 7, 0.035)
    other = COMMAND if spec is SENSORS else SENSORS
    return [
        b"",
        b"\x80\x04\x95 never unpickled",
        b"XX" + good[2:],
        header + good[HEADER.size :],
        good[:-8],
        encode(other, 7, 0.035, other.zeros()),
    ]


@pytest.mark.long
def test_malformed_messages_on_every_topic_are_rejected_and_counted(launcher, tmp_path):
    (hub_port,) = free_ports(1)
    config = tmp_path / "run.toml"
    config.write_text(f"[episode]\nduration = 4.0\nseed = 4\n\n[zenoh]\nhub_port = {hub_port}\n")
    run = launcher("--config", str(config))
    topics = (SENSORS.key, COMMAND.key, PLATFORM.key, TRUTH.key, STATUS.key)
    bad = {key: _bad_payloads(schema.spec_for_key(key)) for key in topics}
    alive: set[str] = set()
    with ZenohBus(connect=[loopback_endpoint(hub_port)]) as peer:
        peer.watch_liveliness(lambda name, up: alive.add(name) if up else alive.discard(name))
        _wait_until(lambda: alive.issuperset(NODE_NAMES), START_TIMEOUT, "all four nodes")
        sent = 0
        while run.proc.poll() is None and "plant" in alive:
            for key, payloads in bad.items():
                for payload in payloads:
                    peer.publish(key, payload)
                    sent += 1
            time.sleep(0.02)
    assert run.wait() == 0, run.stderr
    summary = run.summary()
    print(f"sent {sent} malformed payloads; rejected {summary['rejected']}")
    assert summary["success"] is True and summary["ticks"] == 800
    for node in NODE_NAMES:
        assert summary["rejected"][node] > 0, node
    assert set(summary["rejected_by_reason"]) >= {"too_short", "bad_magic", "bad_version"}
    rec = run.recording()
    assert np.array_equal(rec[SENSORS.key].ticks, np.arange(801))
    assert np.array_equal(rec[COMMAND.key].ticks, np.arange(801))


@pytest.mark.long
def test_well_formed_messages_far_from_the_expected_tick_are_rejected_and_counted(
    launcher, tmp_path
):
    """Ticks 10^12 on every lock-step key and the plant's status, from before tick 0 to the end:
    without a window the platform node takes status(10^12) as the plant's tick."""
    (hub_port,) = free_ports(1)
    config = tmp_path / "run.toml"
    config.write_text(f"[episode]\nduration = 1.0\nseed = 4\n\n[zenoh]\nhub_port = {hub_port}\n")
    run = launcher("--config", str(config))
    far = 10**12
    specs = (SENSORS, COMMAND, PLATFORM, TRUTH, STATUS)
    forged = [encode(s, far, far * 0.005, s.zeros()) for s in specs]
    keys = (SENSORS.key, COMMAND.key, PLATFORM.key, TRUTH.key, PLANT_STATUS_KEY)
    t0 = time.monotonic()
    with ZenohBus(connect=[loopback_endpoint(hub_port)]) as peer:
        while run.proc.poll() is None and time.monotonic() - t0 < START_TIMEOUT:
            for key, payload in zip(keys, forged, strict=True):
                peer.publish(key, payload)
            time.sleep(0.005)
    assert run.wait() == 0, run.stderr
    summary = run.summary()
    print(f"rejected {summary['rejected']} by reason {summary['rejected_by_reason']}")
    assert summary["success"] is True and summary["ticks"] == 200
    for node in NODE_NAMES:
        assert summary["rejected"][node] > 0, node
    assert summary["rejected_by_reason"].get("tick_out_of_window", 0) > 0
    rec = run.recording()
    for key in (SENSORS.key, COMMAND.key, PLATFORM.key, TRUTH.key):
        last = 201 if key == PLATFORM.key else 200  # every real row and nothing else
        assert np.array_equal(rec[key].ticks, np.arange(last + 1)), key


@pytest.mark.long
def test_realtime_run_counts_and_records_every_late_command(launcher):
    """Paced by the wall clock; each late tick is one robot/late message in the recording, and
    the summary's count and longest run agree with them."""
    run = launcher("--mode", "realtime", "--duration", "3", "--watchdog", "0")
    t0 = time.monotonic()
    assert run.wait() == 0, run.stderr
    summary = run.summary()
    assert summary["mode"] == "realtime" and summary["ticks"] == 600
    late = summary["late_commands"]
    assert f"{late} late commands" in run.stdout
    assert time.monotonic() - t0 > 3.0  # paced by the wall clock, not as fast as possible
    rec = run.recording()
    events = rec.get(schema.LATE.key)
    ticks = np.zeros(0, int) if events is None else events.ticks.astype(int)
    assert ticks.size == late
    if late:
        held, streak = events.field("command_tick")[:, 0], events.field("streak")[:, 0]
        assert np.all(held < ticks - 1)  # the plant held an older command than command(k-1)
        assert int(streak.max()) == summary["longest_late"]
        runs = np.split(ticks, np.flatnonzero(np.diff(ticks) > 1) + 1)
        assert max(len(r) for r in runs) == summary["longest_late"]
    print(f"real-time 3 s: {late} late commands of 600, longest run {summary['longest_late']}")


@pytest.mark.long
def test_a_stalled_stabilizer_trips_the_realtime_watchdog(launcher):
    """Commands late for longer than run.watchdog stop the run, and the summary says why."""
    run = launcher("--mode", "realtime", "--duration", "30", "--watchdog", "0.05")
    stabilizer = run.node_pid("stabilizer")
    _wait_until(lambda: _recorded_ticks(run.out) > 50, START_TIMEOUT, "the episode to run")
    os.kill(stabilizer, signal.SIGSTOP)
    try:
        assert run.wait(timeout=10) == 1
    finally:
        if _running(stabilizer):
            os.kill(stabilizer, signal.SIGCONT)
    summary = run.summary()
    assert "watchdog" in summary["aborted"] and summary["success"] is None
    assert summary["longest_late"] == 11  # 0.05 s = 10 ticks; the 11th stops the run
    assert "watchdog" in run.stderr
    events = run.recording()[schema.LATE.key]
    assert events.field("streak")[-1, 0] == 11


@pytest.mark.long
def test_killed_launcher_leaves_no_node_behind(launcher):
    run = launcher("--duration", "60")
    pids = {name: run.node_pid(name) for name in NODE_NAMES}
    _wait_until(lambda: _recorded_ticks(run.out) > 20, START_TIMEOUT, "the episode to run")
    os.kill(run.proc.pid, signal.SIGKILL)
    run.wait(timeout=5)
    _wait_until(lambda: not any(_running(p) for p in pids.values()), 2.0, "the nodes to exit")
    summary = run.summary()
    assert summary["provisional"] is False and summary["ticks"] > 20
    assert run.recording()[SENSORS.key].ticks.size > 20


@pytest.mark.long
def test_interrupted_launcher_stops_its_nodes_and_keeps_the_recording(launcher):
    run = launcher("--duration", "60")
    pids = [run.node_pid(name) for name in NODE_NAMES]
    _wait_until(lambda: _recorded_ticks(run.out) > 20, START_TIMEOUT, "the episode to run")
    t0 = time.monotonic()
    os.kill(run.proc.pid, signal.SIGINT)
    assert run.wait(timeout=5) == 130
    assert time.monotonic() - t0 < 1.5
    assert not any(_running(p) for p in pids)
    assert "interrupted" in run.stderr
    assert run.summary()["aborted"] and run.recording()[SENSORS.key].ticks.size > 20


@pytest.mark.long
def test_a_frozen_node_aborts_the_lock_step_and_is_killed(launcher):
    """SIGSTOP keeps the sockets open: only the lease (1 s) or the step time-out can tell."""
    run = launcher("--duration", "60")
    platform, plant = run.node_pid("platform"), run.node_pid("plant")
    _wait_until(lambda: _recorded_ticks(run.out) > 20, START_TIMEOUT, "the episode to run")
    t0 = time.monotonic()
    os.kill(platform, signal.SIGSTOP)
    _wait_until(lambda: not _running(plant), 3.0, "the plant to abort")
    print(f"plant aborted {time.monotonic() - t0:.2f} s after the platform froze")
    assert run.wait(timeout=5) == 1
    assert not _running(platform)  # the launcher killed it by pid
    # The plant names the node it lost and the launcher passes the plant's last log lines on.
    # (The recorder can only infer the cause: the nodes the launcher stops afterwards may leave
    # before the frozen one's lease runs out.)
    assert "platform lost" in run.stderr
    assert run.summary()["aborted"]


@pytest.mark.slow  # 30 s; the short learned runs over Zenoh and the parity test stay in CI
@pytest.mark.skipif(not default_model_path().exists(), reason="no embedded model")
def test_learned_stabilizer_runs_20s_over_zenoh(launcher):
    """The embedded model in the stabilizer process, 4000 lock-step ticks, actions recorded."""
    run = launcher(
        "--controller", "gss", "--seed", "3", "--duration", "20", "--preset", "table9-row1"
    )
    assert run.wait(timeout=300) == 0, run.stderr
    summary = run.summary()
    assert summary["success"] is True and summary["ticks"] == 4000
    rec = run.recording()
    stab = rec[schema.STABILIZER.key]
    assert np.array_equal(stab.ticks, rec[SENSORS.key].ticks)  # one per sensor tick, 0..4000
    active = stab.field("active")
    assert np.all(active.sum(axis=1) == 12)  # twelve actions selected every tick
    assert np.all(np.isfinite(stab.field("x")))
