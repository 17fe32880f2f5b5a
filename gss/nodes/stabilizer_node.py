"""The stabilizer node: runs the stabilizer's step on sensors(k) and platform(k), publishes
command(k).

After each command it publishes ``gss/stabilizer`` (selected actions, formula levels, θ̈, q, θ^d,
stance and the estimated x) so a recording of the run is also training data.

It sees only ``robot/sensors`` and ``platform/state`` (blocks of ticks, sent ahead), never
``robot/truth``. platform(k) left the platform before the plant could publish sensors(k), but
routes differ, so a sensors message whose platform state has not arrived yet waits for it
(``gss replay`` sends each tick's state with its sensors), and sensors are handled in tick order
(commands act a tick late, so the plant may send sensors(k+1) while command(k) is computed). The
controller runs once per tick: when the plant repeats sensors(k) (it does at tick 0 while routes
form), the cached command(k) is sent again, so the controller's state and random draws do not
depend on the transport.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from gss.catalog import CONTROL_DT
from gss.control.targets import stance_code
from gss.episode.spec import episode_rngs
from gss.episode.steps import StabilizerStep, StepOutput
from gss.nodes import FINAL_KEY, PLATFORM_AHEAD, Node
from gss.nodes.readings import sensor_reading
from gss.run_config import RunConfig
from gss.schema import (
    COMMAND,
    PLATFORM,
    SENSORS,
    STABILIZER,
    Message,
    SchemaError,
    encode,
    rows_of,
)
from gss.transport.bus import Bus

log = logging.getLogger(__name__)


class StabilizerNode(Node):
    name = "stabilizer"

    def __init__(self, bus: Bus, cfg: RunConfig, step: StabilizerStep | None = None) -> None:
        super().__init__(bus, cfg)
        # the estimator and the controller, as in the one-process runner (gss.episode.steps)
        self.step = step or StabilizerStep(cfg.episode)
        self._platform: dict[int, Message] = {}  # platform states by tick, not yet used
        self._pruned = 0  # every platform state before this tick is gone from _platform
        self._sensors: dict[int, Message] = {}  # sensors waiting for their platform state
        self._lock = threading.Lock()
        self._compute: list[float] = []  # s per controller tick (estimator and command)
        self.step.reset(episode_rngs(cfg.episode.seed)["controller"])
        self.bad_commands = 0
        self._last = -1
        self._cached = b""
        self._buf = COMMAND.zeros()
        self._pos = COMMAND.slices["joint_pos"]
        self._vel = COMMAND.slices["joint_vel"]
        self._stance = COMMAND.slices["stance"]
        self._record = STABILIZER.zeros()

    def start(self) -> None:
        self.subscribe(SENSORS.key, self._on_sensors, expect=lambda: self._last + 1)
        self.subscribe(
            PLATFORM.key,
            self._on_platform,
            expect=lambda: self._last + 1,
            ahead=PLATFORM_AHEAD,
        )
        self.subscribe(FINAL_KEY, self._on_final)
        super().start()

    def _on_sensors(self, msg: Message) -> None:
        with self._lock:  # the two subscriptions may call back from different threads
            if self.done.is_set() or msg.tick < self._last:
                return
            if msg.tick == self._last:
                if self._cached:
                    self.bus.publish(COMMAND.key, self._cached)
                return
            self._sensors[msg.tick] = msg
            self._run_ready()

    def _on_platform(self, msg: Message) -> None:
        with self._lock:
            for row in rows_of(msg, CONTROL_DT):
                if row.tick >= self._pruned:  # (never below the last tick handled)
                    self._platform.setdefault(row.tick, row)
            self._run_ready()

    def _run_ready(self) -> None:
        """Handle the waiting sensor messages in tick order, each once its platform state is
        in (the plant may already have sent sensors(k+1) while command(k) is computed)."""
        while self._sensors and not self.done.is_set():
            k = min(self._sensors)
            platform = self._platform.get(k)
            if platform is None:
                return
            self._handle(self._sensors.pop(k), platform)
            for old in range(self._pruned, k):  # (real time may skip ticks)
                self._platform.pop(old, None)
            self._pruned = k

    def _handle(self, msg: Message, platform: Message) -> None:
        self._last = self.tick = msg.tick
        self.handled += 1
        t0 = time.perf_counter()
        out = self.step.step(
            sensor_reading(msg), platform["pose"], platform["vel"], platform["acc"]
        )
        self._compute.append(time.perf_counter() - t0)
        self._buf[self._pos] = out.pos
        self._buf[self._vel] = out.vel
        self._buf[self._stance] = stance_code(out.stance)
        try:
            self._cached = encode(COMMAND, msg.tick, msg.sim_time, self._buf)
        except SchemaError as err:  # a NaN command never leaves the process
            self.bad_commands += 1
            self._cached = b""
            log.error("stabilizer: command of tick %d not sent: %s", msg.tick, err)
            return
        self.bus.publish(COMMAND.key, self._cached)
        # the tick's transition data, for the recordings
        record = fill_record(self._record, out)
        self.bus.publish(STABILIZER.key, encode(STABILIZER, msg.tick, msg.sim_time, record))

    def compute_ms(self) -> tuple[float, float]:
        """(median, 99th percentile) of the controller's compute per tick, ms (NaN: none)."""
        if not self._compute:
            return float("nan"), float("nan")
        ms = np.array(self._compute) * 1e3
        return float(np.median(ms)), float(np.percentile(ms, 99))

    def _on_final(self, msg: Message) -> None:
        self.finish()


def fill_record(buf: np.ndarray, out: StepOutput) -> np.ndarray:
    """The stabilizer message data of a tick, in schema order (x is zero without an estimate;
    the node always runs the estimator)."""
    sl, last = STABILIZER.slices, out.last
    buf[sl["active"]], buf[sl["level"]] = last.active, last.level
    buf[sl["ddtheta"]], buf[sl["q"]] = last.ddtheta, last.q
    buf[sl["theta_d"]] = out.theta_d
    buf[sl["stance"]] = stance_code(out.stance)
    buf[sl["x"]] = 0.0 if out.x is None else out.x
    return buf
