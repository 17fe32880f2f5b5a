"""Zenoh between real OS processes on 127.0.0.1: lock-step, gossip, rejects, liveliness, exit.

Every child is started through the ``spawn`` fixture, killed by its pid at the end, and the
fixture asserts that no child of this process is left alive.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gss import schema
from gss.schema import COMMAND, HEADER, SENSORS, STATUS, encode
from gss.transport import TypedSubscriber
from gss.transport.zenoh_bus import ZenohBus, build_config, free_ports, loopback_endpoint

HELPER = Path(__file__).parent / "helpers" / "echo_node.py"
START_TIMEOUT = 15.0


def _live_children() -> list[int]:
    """Pids whose parent is this process and that are not zombies (Linux /proc)."""
    me, out = os.getpid(), []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) == me and state != "Z":
            out.append(int(entry.name))
    return out


@pytest.fixture
def spawn(tmp_path):
    """Start ``echo_node.py`` children; kill each by pid afterwards, whatever happened."""
    procs: list[tuple[subprocess.Popen, Path]] = []

    def start(*args: str) -> subprocess.Popen:
        log_path = tmp_path / f"child{len(procs)}.log"
        with open(log_path, "w") as log:
            proc = subprocess.Popen(
                [sys.executable, str(HELPER), *args], stdout=log, stderr=subprocess.STDOUT
            )
        procs.append((proc, log_path))
        return proc

    before = set(_live_children())
    try:
        yield start
    finally:
        for proc, _ in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
        for proc, log_path in procs:
            proc.wait(timeout=10)
            print(f"--- child {proc.pid} rc={proc.returncode}\n{log_path.read_text()}")
        left = set(_live_children()) - before
        assert not left, f"children still alive: {left}"


class Liveliness:
    """Collects (name, alive, time) events from ``watch_liveliness`` and waits for them."""

    def __init__(self) -> None:
        self.events: list[tuple[str, bool, float]] = []
        self._cond = threading.Condition()

    def __call__(self, name: str, alive: bool) -> None:
        with self._cond:
            self.events.append((name, alive, time.monotonic()))
            self._cond.notify_all()

    def wait(self, name: str, alive: bool, timeout: float) -> float:
        """Time at which ``name`` reached state ``alive``; fails after ``timeout``."""
        with self._cond:
            ok = self._cond.wait_for(lambda: self._state(name) is alive, timeout)
            assert ok, f"{name} did not become alive={alive} in {timeout} s: {self.events}"
            return next(t for n, _, t in reversed(self.events) if n == name)

    def _state(self, name: str) -> bool | None:
        return next((a for n, a, _ in reversed(self.events) if n == name), None)


def _wait_until(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def _malformed_sensor_payloads() -> list[bytes]:
    good = encode(SENSORS, 3, 0.015, SENSORS.zeros())
    forged = HEADER.pack(schema.MAGIC, schema.SCHEMA_VERSION + 1, SENSORS.type_id, 0, 3, 0.015)
    nan_time = HEADER.pack(schema.MAGIC, schema.SCHEMA_VERSION, SENSORS.type_id, 0, 3, np.nan)
    return [
        b"",
        b"\x80\x04\x95 not a pickle, never unpickled",
        b"XX" + good[2:],
        forged + good[HEADER.size :],
        good[:-8],
        encode(COMMAND, 3, 0.015, COMMAND.zeros()),
        nan_time + good[HEADER.size :],
        good[:4] + (999).to_bytes(2, "little") + good[6:],
    ]


def test_config_is_a_loopback_peer_without_multicast():
    conf = {k: json.loads(v) for k, v in build_config().items()}
    assert conf["mode"] == "peer"
    assert conf["listen/endpoints"] == ["tcp/127.0.0.1:0"]
    assert conf["connect/endpoints"] == []
    assert conf["scouting/multicast/enabled"] is False
    assert conf["scouting/gossip/enabled"] is True
    assert conf["transport/link/tx/lease"] == 1000
    conf = build_config(["tcp/127.0.0.1:7000"], ["tcp/127.0.0.1:7001"], 0.25, gossip=False)
    assert json.loads(conf["listen/endpoints"]) == ["tcp/127.0.0.1:7000"]
    assert json.loads(conf["connect/endpoints"]) == ["tcp/127.0.0.1:7001"]
    assert json.loads(conf["transport/link/tx/lease"]) == 250
    assert json.loads(conf["scouting/gossip/enabled"]) is False
    assert json.loads(build_config([])["listen/endpoints"]) == []
    with pytest.raises(ValueError):
        build_config(["127.0.0.1:7000"])
    with pytest.raises(ValueError):
        build_config(lease_s=0)
    ports = free_ports(3)
    assert len(set(ports)) == 3 and loopback_endpoint(ports[0]) == f"tcp/127.0.0.1:{ports[0]}"


def test_lock_step_hub_and_spoke_with_gossip_and_rejects(spawn):
    """Hub (this process) <- echo, hub <- listener; the listener only knows the hub, yet it
    receives every command the echo sends (gossip gives it a direct link)."""
    (port,) = free_ports(1)
    hub_ep = loopback_endpoint(port)
    with ZenohBus(listen=[hub_ep]) as hub:
        alive = Liveliness()
        hub.watch_liveliness(alive)
        commands = TypedSubscriber(hub, COMMAND)
        echo_status = TypedSubscriber(hub, "sim/status/echo")
        listener_status = TypedSubscriber(hub, "sim/status/listener")
        spawn("echo", "--name", "echo", "--connect", hub_ep)
        spawn("listen", "--name", "listener", "--connect", hub_ep, "--wait-for", "echo")
        alive.wait("echo", True, START_TIMEOUT)
        alive.wait("listener", True, START_TIMEOUT)

        # Warm-up on tick 0 until the echo's subscription has reached us: only then is the
        # exchange lock-step, and from then on nothing may be lost.
        data = SENSORS.zeros()
        reply = None
        deadline = time.monotonic() + START_TIMEOUT
        while reply is None and time.monotonic() < deadline:
            hub.publish_msg(SENSORS, 0, 0.0, data)
            reply = commands.get(timeout=0.1)
        assert reply is not None and reply.tick == 0
        while commands.get(timeout=0.2) is not None:
            pass

        rng = np.random.default_rng(1)
        bad = _malformed_sensor_payloads()
        n, rtts = 1000, []
        for k in range(1, n + 1):
            data = rng.normal(size=SENSORS.size)
            t0 = time.perf_counter()
            hub.publish_msg(SENSORS, k, k * 0.005, data)
            reply = commands.get(timeout=2.0)
            rtts.append(time.perf_counter() - t0)
            assert reply is not None, f"command {k} lost"
            assert reply.tick == k and reply.sim_time == k * 0.005
            assert reply["joint_pos"].tobytes() == data[SENSORS.slices["joint_pos"]].tobytes()
            assert np.array_equal(reply["joint_vel"], data[SENSORS.slices["ft_left"]].repeat(2))
            if k % (n // len(bad)) == 0:
                hub.publish(SENSORS.key, bad[k // (n // len(bad)) - 1])
        median_us = statistics.median(rtts) * 1e6
        print(f"zenoh round trip median {median_us:.0f} us, max {max(rtts) * 1e3:.1f} ms")

        def status(sub: TypedSubscriber, field: str) -> float:
            return -1.0 if sub.latest is None else float(sub.latest[field][0])

        _wait_until(lambda: status(echo_status, "rejected") == len(bad), 5, "echo rejects")
        _wait_until(lambda: status(listener_status, "ticks") == n, 5, "listener ticks")
        assert status(echo_status, "ticks") >= n + 1
        assert status(listener_status, "rejected") == 0
        assert commands.rejected == 0 and commands.get(timeout=0.05) is None
        assert echo_status.rejected == listener_status.rejected == 0
        assert echo_status.latest.spec is STATUS


def test_killed_and_frozen_peers_are_seen_through_liveliness(spawn):
    (port,) = free_ports(1)
    hub_ep = loopback_endpoint(port)
    with ZenohBus(listen=[hub_ep], lease_s=1.0) as hub:
        alive = Liveliness()
        hub.watch_liveliness(alive)
        killed = spawn("echo", "--name", "killed", "--connect", hub_ep)
        frozen = spawn("echo", "--name", "frozen", "--connect", hub_ep)
        alive.wait("killed", True, START_TIMEOUT)
        alive.wait("frozen", True, START_TIMEOUT)

        t0 = time.monotonic()
        os.kill(killed.pid, signal.SIGKILL)
        seen = alive.wait("killed", False, 1.0)
        print(f"killed peer seen after {(seen - t0) * 1e3:.1f} ms")
        assert seen - t0 < 1.0
        killed.wait(timeout=5)

        t0 = time.monotonic()
        os.kill(frozen.pid, signal.SIGSTOP)  # sockets stay open: only the lease can tell
        try:
            seen = alive.wait("frozen", False, 3.0)
        finally:
            os.kill(frozen.pid, signal.SIGKILL)
            frozen.wait(timeout=5)
        print(f"frozen peer seen after {(seen - t0) * 1e3:.0f} ms (lease 1 s)")


def test_process_with_callback_subscriber_exits_without_close(spawn):
    """Zenoh's callback thread is joined before atexit; our exit hook must close first."""
    proc = spawn("noclose", "--listen", "tcp/127.0.0.1:0")
    assert proc.wait(timeout=START_TIMEOUT) == 0


def test_two_sessions_in_one_process_and_clean_close():
    (port,) = free_ports(1)
    ep = loopback_endpoint(port)
    with ZenohBus(listen=[ep]) as a, ZenohBus(connect=[ep]) as b:
        alive = Liveliness()
        a.watch_liveliness(alive)
        token = b.declare_liveliness("b")
        alive.wait("b", True, START_TIMEOUT)
        q = a.queue_subscriber("sim/**")
        t0 = time.monotonic()
        assert q.get(timeout=0.05) is None and time.monotonic() - t0 >= 0.04
        payload = encode(STATUS, 1, 0.0, [0.0, 1.0, 0.0, 0.0, 0.0])
        got = None
        deadline = time.monotonic() + START_TIMEOUT
        while got is None and time.monotonic() < deadline:
            b.publish("sim/status/b", payload)
            got = q.get(timeout=0.1)
        assert got == payload and q.last_key == "sim/status/b"
        token.undeclare()
        token.undeclare()
        alive.wait("b", False, 2.0)
        with pytest.raises(ValueError):
            b.publish("sim/*", payload)
    a.close()  # idempotent after __exit__
    assert a.closed and b.closed
    with pytest.raises(RuntimeError):
        a.publish("sim/other", payload)
