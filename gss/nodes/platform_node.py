"""The platform node: sends the platform's states ahead of the plant, in blocks of ticks.

The whole seeded trajectory is generated at start-up (gss.episode.spec.platform_trajectory at the
control dt), so sending is a table look-up and the motion is the same on every bus and in a
one-process episode. The states go out in blocks of ``PLATFORM_BLOCK`` ticks, one
``platform/state`` message each (tick-aligned: 0..19, 20..39, ...), paced by the plant's status
(``sim/status``, every ``PLANT_STATUS_EVERY`` ticks): whenever the plant reports tick j, every
block up to tick j + 1 + ``PLATFORM_LEAD`` is on its way. So the state the plant's next step
needs is always in before that step is due, the bus carries one platform message per block
instead of one per tick, and this node hears one plant message in twenty, not every sensors
message. Nothing past the episode's last tick + 1 is sent. Until the plant reports a tick past
0, the first blocks are repeated (the plant resets the robot on platform(0)), so a route that
is still forming at start-up loses nothing.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from gss.catalog import CONTROL_DT
from gss.episode.spec import platform_trajectory
from gss.nodes import (
    FINAL_KEY,
    LOCKSTEP_AHEAD,
    PLANT_STATUS_EVERY,
    PLANT_STATUS_KEY,
    PLATFORM_BLOCK,
    PLATFORM_LEAD,
    Node,
)
from gss.run_config import RunConfig
from gss.schema import PLATFORM, Message, encode
from gss.transport.bus import Bus
from platform_sim.motion import PlatformTrajectory

REPEAT_S = 0.05  # s between repeats of the first blocks until the plant is past tick 0


def platform_rows(traj: PlatformTrajectory) -> np.ndarray:
    """(N, PLATFORM.size) message data in the schema's field order, one row per tick."""
    rows = np.hstack([traj.pose, traj.vel, traj.acc, traj.impact[:, None], traj.push])
    assert rows.shape[1] == PLATFORM.size
    return rows


def make_trajectory(cfg: RunConfig) -> PlatformTrajectory:
    """The run's platform motion, drawn exactly as an in-process episode of the same seed."""
    return platform_trajectory(cfg.episode, CONTROL_DT)


class PlatformNode(Node):
    """Keeps the platform states up to the plant's reported tick + 1 + PLATFORM_LEAD sent, in
    whole blocks, each once; after the last sample of the table it holds that sample."""

    name = "platform"

    def __init__(self, bus: Bus, cfg: RunConfig) -> None:
        super().__init__(bus, cfg)
        self.trajectory = make_trajectory(cfg)
        self._rows = platform_rows(self.trajectory)
        self._plant = -1  # the newest tick the plant reported
        self._sent = -1  # newest platform tick published
        self._newest = cfg.episode.ticks + 1  # the newest state the plant's last step needs
        self._next_repeat = 0.0
        self._lock = threading.Lock()  # the plant's status (bus thread) and poll's repeats

    def start(self) -> None:
        self.subscribe(
            PLANT_STATUS_KEY,
            self._on_plant,
            expect=lambda: max(self._plant, 0),
            ahead=PLANT_STATUS_EVERY + LOCKSTEP_AHEAD,
        )
        self.subscribe(FINAL_KEY, self._on_final)
        super().start()
        self._send_up_to(0)

    def _publish_block(self, first: int) -> int:
        """platform(first .. the block's end), clipped to the newest state the plant's last step
        needs; returns the block's last tick."""
        last = min(first + PLATFORM_BLOCK - 1, self._newest)
        idx = np.minimum(np.arange(first, last + 1), len(self._rows) - 1)
        self.bus.publish(PLATFORM.key, encode(PLATFORM, first, first * CONTROL_DT, self._rows[idx]))
        return last

    def _send_up_to(self, plant_tick: int) -> None:
        """Every block up to plant_tick + 1 + PLATFORM_LEAD not sent yet."""
        target = min(plant_tick + 1 + PLATFORM_LEAD, self._newest)
        with self._lock:
            while self._sent < target:
                self._sent = self._publish_block(self._sent + 1)

    def _repeat_first_blocks(self) -> None:
        with self._lock:
            first = 0
            while first <= self._sent:
                first = self._publish_block(first) + 1

    def _on_plant(self, msg: Message) -> None:
        if msg.tick <= self._plant or self.done.is_set():
            return  # an older or repeated status
        self._plant = self.tick = msg.tick
        self.handled += 1
        self._send_up_to(msg.tick)

    def _on_final(self, msg: Message) -> None:
        self.tick = max(self.tick, msg.tick)  # (the recorder waits for the final tick's status)
        self.finish()

    def poll(self, timeout: float) -> None:
        if self._plant < 1 and not self.done.is_set():
            now = time.monotonic()
            if now >= self._next_repeat:
                self._next_repeat = now + REPEAT_S
                self._repeat_first_blocks()
            timeout = min(timeout, REPEAT_S)
        super().poll(timeout)
