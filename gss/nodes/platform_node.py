"""The platform node: answers the plant's sensors(k) with the platform states of ticks k+1 to
k+1+PLATFORM_LEAD.

The whole seeded trajectory is generated at start-up (gss.episode.spec.platform_trajectory at the
control dt), so answering is a table look-up and the motion is the same on every bus and in a
one-process episode. Answering ahead means the state the plant's next step needs is in before
that step is due, instead of one Zenoh round trip after each tick's sensors; the lead is bounded
by the plant's own progress, and nothing past the episode's last tick + 1 is sent. Before the
first sensors message it repeats platform(0) (the plant resets the robot on that pose), so a
route that is still forming at start-up loses nothing.
"""

from __future__ import annotations

import time

import numpy as np

from gss.catalog import CONTROL_DT
from gss.episode.spec import platform_trajectory
from gss.nodes import FINAL_KEY, PLATFORM_LEAD, Node
from gss.run_config import RunConfig
from gss.schema import PLATFORM, SENSORS, Message, encode
from gss.transport.bus import Bus
from platform_sim.motion import PlatformTrajectory

REPEAT_S = 0.05  # s between repeats of platform(0) until the plant starts


def platform_rows(traj: PlatformTrajectory) -> np.ndarray:
    """(N, PLATFORM.size) message data in the schema's field order, one row per tick."""
    rows = np.hstack([traj.pose, traj.vel, traj.acc, traj.impact[:, None], traj.push])
    assert rows.shape[1] == PLATFORM.size
    return rows


def make_trajectory(cfg: RunConfig) -> PlatformTrajectory:
    """The run's platform motion, drawn exactly as an in-process episode of the same seed."""
    return platform_trajectory(cfg.episode, CONTROL_DT)


class PlatformNode(Node):
    """Publishes platform(k+1..k+1+PLATFORM_LEAD) for each sensors(k), each state once (a
    repeated sensors(k) gets its answers again); after the last sample it holds that sample."""

    name = "platform"

    def __init__(self, bus: Bus, cfg: RunConfig) -> None:
        super().__init__(bus, cfg)
        self.trajectory = make_trajectory(cfg)
        self._rows = platform_rows(self.trajectory)
        self._last = -1  # last sensors tick answered
        self._sent = 0  # newest platform tick published (platform(0) goes out at start)
        self._newest = cfg.episode.ticks + 1  # the newest state any sensors(k) is answered with
        self._next_repeat = 0.0

    def start(self) -> None:
        self.subscribe(SENSORS.key, self._on_sensors, expect=lambda: self._last + 1)
        self.subscribe(FINAL_KEY, self._on_final)
        super().start()
        self._publish_state(0)

    def _publish_state(self, k: int) -> None:
        row = self._rows[min(k, len(self._rows) - 1)]
        self.bus.publish(PLATFORM.key, encode(PLATFORM, k, k * CONTROL_DT, row))

    def _on_sensors(self, msg: Message) -> None:
        if msg.tick < self._last or self.done.is_set():
            return  # a stale repeat
        first = msg.tick + 1
        if msg.tick > self._last:
            self._last = self.tick = msg.tick
            self.handled += 1
            first = max(first, self._sent + 1)  # (a repeat gets all its answers again)
        last = min(msg.tick + 1 + PLATFORM_LEAD, self._newest)
        for k in range(first, last + 1):
            self._publish_state(k)
        self._sent = max(self._sent, last)

    def _on_final(self, msg: Message) -> None:
        self.finish()

    def poll(self, timeout: float) -> None:
        if self._last < 0 and not self.done.is_set():
            now = time.monotonic()
            if now >= self._next_repeat:
                self._next_repeat = now + REPEAT_S
                self._publish_state(0)
            timeout = min(timeout, REPEAT_S)
        super().poll(timeout)
