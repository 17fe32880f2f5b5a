"""The co-simulation nodes: platform, plant, stabilizer and recorder, each on any ``Bus``.

A node is driven by ``start()`` then ``poll(timeout)`` until ``done`` is set, and ``close()``.
Messages are answered in bus callbacks, so on the synchronous in-process bus a whole tick
(sensors out, command and platform back) happens inside the plant's publish; over Zenoh the same
callbacks run on Zenoh's thread and ``poll`` only paces status messages and waits. The launcher
runs four processes (one node each) or all four in one process; the node code is the same.

Keys besides the schema's own: each node reports its counters on ``sim/status/<node>``, the
plant on ``sim/status``; ``sim/status/final`` carries the plant's last counters and means the
episode is over. Liveliness tokens are the node names (plus ``launcher``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

from gss.catalog import CONTROL_DT
from gss.run_config import RunConfig
from gss.schema import STATUS
from gss.transport.bus import Bus, Handle, TypedSubscriber

log = logging.getLogger(__name__)

NODE_NAMES = ("platform", "plant", "stabilizer", "recorder")
LAUNCHER = "launcher"
PLANT_STATUS_KEY = "sim/status"
FINAL_KEY = "sim/status/final"

# Every node stamps tick k with sim_time k * CONTROL_DT (gss.catalog), as the plant does; the
# plant node checks its plant ticks at that period.
TICK_BEHIND = 400  # ticks (2 s) a message may trail the expected tick (late or repeated)
# ticks a lock-step message may lead the one expected: the reply to tick k is k or k + 1
LOCKSTEP_AHEAD = 2
PLANT_STATUS_EVERY = 20  # ticks between the plant's status messages (0.1 s of simulated time)
# The platform's trajectory is a table drawn at start-up, so the platform node sends it ahead in
# blocks of PLATFORM_BLOCK ticks (one platform/state message each), paced by the plant's
# status: it keeps PLATFORM_LEAD ticks beyond the plant's last reported tick on their way. The
# bus then carries one platform message per 20 ticks, and the platform node hears 1 plant
# message in 20 instead of every sensors message (docs/timing.md, "The platform sends its table
# ahead").
PLATFORM_BLOCK = PLANT_STATUS_EVERY
PLATFORM_LEAD = 2 * PLATFORM_BLOCK
# ticks a platform block's first tick may lead the platform state a node waits for
PLATFORM_AHEAD = PLATFORM_LEAD + PLATFORM_BLOCK

EXIT_OK = 0
EXIT_FAILED = 1  # the node itself failed (e.g. the recorder could not write its file)
EXIT_ABORTED = 3  # a lost peer, a time-out or a start-up failure stopped the episode
EXIT_STOPPED = 4  # stopped from outside: a signal, the launcher or the parent went away


def status_key(node: str) -> str:
    return f"sim/status/{node}"


def reason_file(out: str | Path, node: str) -> Path:
    """Where a node process leaves the line saying why it ended, so the launcher can name the
    real cause instead of guessing it from which peer vanished."""
    return Path(out) / "logs" / f"{node}.reason"


class Peers:
    """Liveliness of the other nodes: who is up now and who went away after being seen."""

    def __init__(self, bus: Bus, on_lost: Callable[[str], None] | None = None) -> None:
        self._lock = threading.Lock()
        self.alive: set[str] = set()
        self.lost: list[str] = []
        self._on_lost = on_lost
        self._handle = bus.watch_liveliness(self._on_change)

    def _on_change(self, name: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self.alive.add(name)
                return
            if name not in self.alive:
                return
            self.alive.discard(name)
            self.lost.append(name)
        if self._on_lost is not None:
            self._on_lost(name)

    def up(self, *names: str) -> bool:
        with self._lock:
            return self.alive.issuperset(names)

    def missing(self, *names: str) -> list[str]:
        with self._lock:
            return [n for n in names if n not in self.alive]

    def was_lost(self, name: str) -> bool:
        with self._lock:
            return name in self.lost

    def undeclare(self) -> None:
        self._handle.undeclare()


class Node:
    """What every node shares: its liveliness token, status messages, stop requests."""

    name = "node"

    def __init__(self, bus: Bus, cfg: RunConfig) -> None:
        self.bus = bus
        self.cfg = cfg
        self.done = threading.Event()
        self.exit_code = EXIT_OK
        self.reason = ""
        self.tick = 0  # the last tick this node handled
        self.handled = 0  # messages it acted on
        self._stop_reason: str | None = None
        self._handles: list[Handle] = []
        self._subs: list[TypedSubscriber] = []
        self._rejected_closed = 0  # rejects of the subscriptions close() let go
        self._next_status = 0.0
        self.status_key = status_key(self.name)

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Subscribe, then announce the node (subclasses subscribe before calling this)."""
        self._handles.append(self.bus.declare_liveliness(self.name))
        self.publish_status()

    def poll(self, timeout: float) -> None:
        """Periodic work between messages; waits up to ``timeout`` on a threaded bus."""
        if self._stop_reason is not None and not self.done.is_set():
            self.finish(EXIT_STOPPED, self._stop_reason)
            return
        self._status_if_due()
        if self.bus.threaded and timeout > 0:
            self.done.wait(timeout)

    def stop(self, reason: str) -> None:
        """Ask the node to stop soon (safe from a signal handler: it only sets a value)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def finish(self, code: int = EXIT_OK, reason: str = "") -> None:
        """Report the final counters and mark the node done."""
        if self.done.is_set():
            return
        self.exit_code, self.reason = code, reason
        self.publish_status()
        self.done.set()

    def close(self) -> None:
        self._rejected_closed += sum(s.rejected for s in self._subs)  # the exit line reports it
        for sub in self._subs:
            sub.undeclare()
        for handle in reversed(self._handles):
            handle.undeclare()
        self._subs.clear()
        self._handles.clear()

    # -- status -------------------------------------------------------------------------------
    def subscribe(
        self,
        key: str,
        callback: Callable | None = None,
        expect: Callable[[], int] | None = None,
        ahead: int = LOCKSTEP_AHEAD,
    ) -> TypedSubscriber:
        """A typed subscription; with ``expect`` (the tick this node waits for now) messages
        outside ``tick_window`` of it (``ahead`` ticks in lock-step) are rejected and counted,
        not acted on."""
        window = None if expect is None else (lambda: self.tick_window(expect(), ahead))
        sub = TypedSubscriber(self.bus, key, callback, name=self.name, window=window)
        self._subs.append(sub)
        return sub

    def tick_window(self, expected: int, ahead: int = LOCKSTEP_AHEAD) -> tuple[int, int]:
        """The ticks a message may carry when ``expected`` is due. Lock-step replies are never
        more than a tick ahead (platform blocks: ``PLATFORM_AHEAD``); in real time a node that
        fell behind skips ahead, but never past the episode's last tick."""
        lockstep = ahead
        if self.cfg.run.mode == "realtime":
            ep = self.cfg.episode
            ahead = ep.ticks + 1 - expected
        return max(0, expected - TICK_BEHIND), expected + max(ahead, lockstep)

    @property
    def rejected(self) -> int:
        return sum(s.rejected for s in self._subs) + self._rejected_closed

    def status_values(self) -> dict[str, float]:
        return {
            "late_commands": 0.0,
            "ticks": float(self.handled),
            "rejected": self.rejected,
            "lost_peer": 0.0,
            "longest_late": 0.0,
        }

    def publish_status(self, key: str | None = None) -> None:
        """The node's counters, stamped with the last tick it handled."""
        tick = self.tick
        self.bus.publish_msg(
            STATUS, tick, tick * CONTROL_DT, self.status_values(), key=key or self.status_key
        )
        self._next_status = time.monotonic() + self.cfg.run.status_interval

    def _status_if_due(self) -> None:
        if time.monotonic() >= self._next_status:
            self.publish_status()


def make_node(name: str, bus: Bus, cfg: RunConfig) -> Node:
    """A node by name (imports lazily, so a process loads only what its node needs)."""
    if name == "platform":
        from gss.nodes.platform_node import PlatformNode as cls
    elif name == "plant":
        from gss.nodes.plant_node import PlantNode as cls
    elif name == "stabilizer":
        from gss.nodes.stabilizer_node import StabilizerNode as cls
    elif name == "recorder":
        from gss.nodes.recorder_node import RecorderNode as cls
    else:
        raise ValueError(f"unknown node {name!r}; valid nodes: {', '.join(NODE_NAMES)}")
    return cls(bus, cfg)
