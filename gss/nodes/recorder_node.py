"""The recorder node: every message on the bus into one episode file, without stalling anyone.

The bus callback only enqueues (key, payload): Zenoh delivers a session's samples on one thread,
so a slow subscriber would stall the whole session. A writer thread decodes, counts rejects and
hands rows to an ``EpisodeWriter`` that is flushed every ``flush_interval`` seconds, so a killed
run leaves a readable file up to its last second. The default writer is the rerun ``.rrd`` of
``gss.recording`` (docs/recordings.md); ``gss.data.npz_episode`` writes the same messages as
plain numpy. With ``GSS_VIEWER_URL`` set (``gss launch --view``) the same stream also goes to a
live viewer.

The recorder declares its liveliness token only once it has heard the plant, the platform and
the stabilizer: its single ``**`` subscription is then known to all three, and as the plant does
not start before it sees that token, nothing of the episode is missed.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from gss.catalog import CONTROL_DT
from gss.nodes import EXIT_FAILED, EXIT_OK, EXIT_STOPPED, FINAL_KEY, PLANT_STATUS_KEY, Node, Peers
from gss.recording.layout import episode_file, refuse_overwrite
from gss.run_config import RunConfig
from gss.schema import (
    COMMAND,
    LATE,
    NODE_PEERS,
    PLATFORM,
    SENSORS,
    STATUS,
    TRUTH,
    Message,
    SchemaError,
    check_tick,
    decode,
    rows_of,
    spec_for_key,
)
from gss.transport.bus import Bus, Handle
from robot_io.plant_types import FAILURE_REASONS

log = logging.getLogger(__name__)

LOCKSTEP_KEYS = frozenset((SENSORS.key, TRUTH.key, COMMAND.key, PLATFORM.key))
SENDERS = {
    SENSORS.key: "plant",
    TRUTH.key: "plant",
    LATE.key: "plant",
    PLANT_STATUS_KEY: "plant",
    COMMAND.key: "stabilizer",
    PLATFORM.key: "platform",
}
HEAR_FROM = ("plant", "platform", "stabilizer")
END_GRACE_S = 0.5  # s to wait after the final message for the peers' last messages
DRAIN_EVERY_S = 0.01  # s between the writer thread's passes over its queue


# -- the file -------------------------------------------------------------------------------
class EpisodeWriter(Protocol):
    """Where the recorder's rows go; one per episode."""

    def write(self, key: str, tick: int, sim_time: float, values: np.ndarray) -> None:
        """One message: its key, header and data (the schema's columns for that key)."""

    def flush(self, summary: dict[str, Any] | None = None) -> None:
        """Make everything written so far durable; ``summary`` is provisional."""

    def close(self, summary: dict[str, Any]) -> None:
        """Flush and write the episode's summary."""


def episode_name(cfg: RunConfig) -> str:
    return recording_path(cfg).stem


def recording_path(cfg: RunConfig) -> Path:
    return episode_file(cfg.run.out or "recordings/unnamed", cfg.episode.seed)


def default_writer(path: Path, cfg: RunConfig) -> EpisodeWriter:
    """The ``.rrd`` writer, also streaming to the viewer ``GSS_VIEWER_URL`` names, if any."""
    from gss.recording.rrd_writer import VIEWER_ENV, RrdEpisodeWriter

    name = f"{Path(cfg.run.out or 'unnamed').name}/{episode_name(cfg)}"
    return RrdEpisodeWriter(path, name=name, viewer_url=os.environ.get(VIEWER_ENV) or None)


# -- the node -------------------------------------------------------------------------------
class RecorderNode(Node):
    name = "recorder"

    def __init__(self, bus: Bus, cfg: RunConfig, writer: EpisodeWriter | None = None) -> None:
        super().__init__(bus, cfg)
        self.path = recording_path(cfg)
        if writer is None:
            refuse_overwrite(self.path, cfg.run.overwrite)
        self.writer = writer or default_writer(self.path, cfg)
        self.n = cfg.episode.ticks
        self.counts: Counter[str] = Counter()
        self.rejects: Counter[str] = Counter()
        self.duplicates = 0
        self.heard: set[str] = set()
        self.status: dict[str, tuple[int, dict[str, float]]] = {}
        self.final: tuple[int, dict[str, float]] | None = None
        self.summary: dict[str, Any] = {}
        self.failure: tuple[float, int] | None = None
        self._q: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._last_tick: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._final_at = 0.0
        self._plant_lost_at = 0.0
        self._acked = False
        self._token: Handle | None = None
        self.write_failed = False  # the file could not be written
        self._thread = threading.Thread(target=self._drain, name="recorder-writer", daemon=True)

    def start(self) -> None:
        self._handles.append(self.bus.subscribe("**", self._enqueue))
        self.peers = Peers(self.bus)
        self._handles.append(self.peers)
        self._thread.start()
        self.publish_status()  # no token yet: see poll

    def _enqueue(self, key: str, payload: bytes) -> None:
        self._q.put((key, payload))

    @property
    def rejected(self) -> int:
        return sum(self.rejects.values())

    def status_values(self) -> dict[str, float]:
        written = float(sum(self.counts.values()))
        return {
            "late_commands": 0.0,
            "ticks": written,
            "rejected": self.rejected,
            "lost_peer": 0.0,
            "longest_late": 0.0,
        }

    def poll(self, timeout: float) -> None:
        with self._lock:
            heard = self.heard.issuperset(HEAR_FROM)
            final = self.final
        if heard and self._token is None:
            self._token = self.bus.declare_liveliness(self.name)
            self._handles.append(self._token)
        if final is not None:
            self.tick = final[0] + 1  # tells the plant the final message is in
            if not self._acked:
                self._acked = True
                self.publish_status()
        self._status_if_due()
        if self._closed.is_set():
            self.publish_status()
            self.exit_code = EXIT_STOPPED if self._stop_reason else EXIT_OK
            if self.write_failed:
                self.exit_code, self.reason = EXIT_FAILED, "could not write the recording"

            self.done.set()
        elif self.bus.threaded and timeout > 0:
            self._closed.wait(timeout)

    def close(self) -> None:
        self.stop("closed")
        if self._thread.ident is not None:  # close() also runs when start() never did
            self._thread.join(timeout=5.0)
        super().close()

    # -- the writer thread ------------------------------------------------------------------
    def _drain(self) -> None:
        interval = self.cfg.run.flush_interval
        next_flush = time.monotonic() + interval
        try:
            while True:
                self._handle_queued()
                now = time.monotonic()
                if now >= next_flush:
                    self.writer.flush(self._summary(provisional=True))
                    next_flush = now + interval
                if self._should_close(now):
                    break
                time.sleep(DRAIN_EVERY_S)
            self._handle_queued()  # whatever is queued still goes in
        except Exception:
            self.write_failed = True
            log.exception("recorder: writer thread failed")
        finally:
            self.summary = self._summary(provisional=False)
            try:
                self.writer.close(self.summary)
            except Exception:
                self.write_failed = True
                log.exception("recorder: could not close %s", self.path)
            finally:
                self._closed.set()

    def _handle_queued(self) -> None:
        """Every message queued now. The thread takes them in passes, DRAIN_EVERY_S apart,
        instead of waking for each one: in real time the messages of a tick arrive spaced out,
        and a wake-up per message cost more CPU than writing them (docs/timing.md)."""
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return
            self._handle(*item)

    def _handle(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, spec_for_key(key) or key)
        except SchemaError as err:
            self._reject(key, err)
            return
        if len(msg.data) == msg.spec.size:
            self._record(key, msg)
            return
        # a block of ticks (platform/state), recorded as the ticks' rows; a repeated block is
        # one duplicate
        rows = rows_of(msg, CONTROL_DT)
        last = self._last_tick.get(key, -1)
        if rows[-1].tick <= last:
            self.duplicates += 1
            return
        for row in rows:
            if row.tick > last and not self._record(key, row):
                return  # (the rest of a block out of the window is the same reject)

    def _record(self, key: str, msg: Message) -> bool:
        """Write one message of ``key`` (counted); False if it was rejected."""
        try:
            if key in LOCKSTEP_KEYS:
                check_tick(msg, self.tick_window(self._last_tick.get(key, -1) + 1))
        except SchemaError as err:
            self._reject(key, err)
            return False
        if key in LOCKSTEP_KEYS:
            if msg.tick <= self._last_tick.get(key, -1):
                self.duplicates += 1  # a start-up repeat
                return True
            self._last_tick[key] = msg.tick
        self.writer.write(key, msg.tick, msg.sim_time, msg.data)
        self.counts[key] += 1
        sender = SENDERS.get(key)
        if key == TRUTH.key and self.failure is None and msg["failed"][0]:
            self.failure = (msg.sim_time, int(msg["failure_code"][0]))
        elif msg.spec is STATUS:
            is_plant = key in (PLANT_STATUS_KEY, FINAL_KEY)
            sender = "plant" if is_plant else key.rsplit("/", 1)[1]
            values = {n: float(msg.data[sl][0]) for n, sl in STATUS.slices.items()}
            self.status[sender] = (msg.tick, values)
            if key == FINAL_KEY:
                self._final_at = time.monotonic()
                with self._lock:
                    self.final = (msg.tick, values)
        if sender is not None and sender not in self.heard:
            with self._lock:
                self.heard.add(sender)
        return True

    def _reject(self, key: str, err: SchemaError) -> None:
        self.rejects[err.reason] += 1
        if self.rejects[err.reason] == 1:
            log.error("recorder: rejected payload on %s: %s (further ones counted)", key, err)

    def _should_close(self, now: float) -> bool:
        if self._stop_reason is not None:
            return True
        if self.final is not None:
            final_tick = self.final[0]
            waiting = [
                n
                for n in ("stabilizer", "platform")
                if not self.peers.was_lost(n) and self.status.get(n, (-1,))[0] < final_tick
            ]
            return not waiting or now - self._final_at > END_GRACE_S
        if self.peers.was_lost("plant"):
            if not self._plant_lost_at:
                self._plant_lost_at = now
            return now - self._plant_lost_at > END_GRACE_S
        return False

    def _abort_reason(self, plant: dict[str, float]) -> str:
        """Why the episode stopped early. With the plant's final message, the plant's word: the
        peer whose loss ended it, else its own cause (a time-out, the device), never the
        stabilizer or platform that leave as soon as they hear that message. Without one, the
        plant itself (or another peer) went away, or this recorder was stopped."""
        told = int(plant.get("lost_peer", 0))  # the plant says whose loss ended its run
        if 0 < told <= len(NODE_PEERS):
            return f"{NODE_PEERS[told - 1]} lost"
        if self.final is not None:
            run = self.cfg.run
            streak, limit = int(plant.get("longest_late", 0)), round(run.watchdog / CONTROL_DT)
            if run.mode == "realtime" and limit and streak > limit:
                return (
                    f"watchdog: {streak} commands late in a row "
                    f"(run.watchdog {run.watchdog * 1e3:g} ms)"
                )
            return "the plant stopped the episode (its log says why)"
        lost = [n for n in self.peers.lost if n in HEAR_FROM]
        if lost:
            return f"{lost[0]} lost"
        if self._stop_reason and self._stop_reason != "closed":
            return f"recorder stopped: {self._stop_reason}"
        return "stopped before the end"

    def _summary(self, provisional: bool) -> dict[str, Any]:
        ep, run = self.cfg.episode, self.cfg.run
        final = self.final
        plant = final[1] if final else self.status.get("plant", (0, {}))[1]
        ticks = final[0] if final else max(self._last_tick.get(SENSORS.key, 0), 0)
        failed = self.failure is not None
        aborted = None
        if not provisional and not failed and not (final and ticks >= self.n):
            aborted = f"{self._abort_reason(plant)} at tick {ticks}"
        rejected = {
            n: int(v[1]["rejected"]) for n, v in sorted(self.status.items()) if n in HEAR_FROM
        }
        rejected["recorder"] = self.rejected
        return {
            "episode": episode_name(self.cfg),
            "provisional": provisional,
            "seed": ep.seed,
            "preset": ep.preset,
            "controller": ep.controller,
            "motion": ep.motion,
            "impact": ep.impact,
            "mode": run.mode,
            "bus": run.bus,
            "duration": ep.duration,
            "success": False if failed else (None if provisional or aborted else True),
            "failure_time": self.failure[0] if failed else None,
            "failure_reason": FAILURE_REASONS[self.failure[1]] if failed else "",
            "aborted": aborted,
            "ticks": ticks,
            "sim_time": ticks * CONTROL_DT,
            "late_commands": int(plant.get("late_commands", 0)),
            "longest_late": int(plant.get("longest_late", 0)),
            "rejected": rejected,
            "rejected_by_reason": dict(self.rejects),
            "duplicates": self.duplicates,
            "messages": dict(sorted(self.counts.items())),
            "config": self.cfg.as_dict(),
        }
