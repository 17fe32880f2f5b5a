"""The plant node: the pybullet robot, and the owner of simulation time.

Each tick k it publishes sensors(k) and truth(k) (truth on its own key, for the recorder only).
Commands act one tick after their sensors (``episode.command_delay``, docs/timing.md): the step
k -> k+1 applies command(k - delay). Lock-step: it steps only once that command and platform(k+1)
have both arrived (the platform node sends its states ahead in blocks, paced by this node's
status, and they wait here in tick order), and aborts on a time-out or a lost peer. Real-time:
it steps every control dt of wall-clock time with the newest command and platform state. A
command not there by its deadline is late: the plant holds the previous one (a servo keeps its
last set-point), publishes ``robot/late`` for that tick and counts it; once commands have been
late longer in a row than ``run.watchdog``, it stops the run with that reason, as a servo's
watchdog would.

Tick 0 is always a handshake: sensors(0) is repeated until both replies arrive, because a Zenoh
route is only usable some time after the peer's token is visible. The push of platform(k) acts
during tick k -> k+1, as in ``gss.episode.run.run_episode``.
"""

from __future__ import annotations

import logging
import queue
import time
from dataclasses import dataclass

from gss.catalog import CONTROL_DT
from gss.control.targets import STANCES, MotionTargets
from gss.episode.spec import episode_motion, episode_rngs
from gss.episode.steps import Command, PlantStep
from gss.nodes import (
    EXIT_ABORTED,
    EXIT_OK,
    EXIT_STOPPED,
    FINAL_KEY,
    PLANT_STATUS_EVERY,
    PLANT_STATUS_KEY,
    PLATFORM_AHEAD,
    Node,
    Peers,
    status_key,
)
from gss.nodes.readings import device_truth, fill_sensors, fill_truth
from gss.run_config import RunConfig
from gss.schema import (
    COMMAND,
    LATE,
    NODE_PEERS,
    PLATFORM,
    SENSORS,
    TRUTH,
    Message,
    encode,
    rows_of,
)
from gss.transport.bus import Bus
from platform_sim.presets import DEVICE_PRESET, get_preset
from robot_io.plant_types import GroundTruth, SensorReading
from robot_io.plants import make_plant
from robot_io.pybullet_plant import PlantConfig, PybulletPlant
from robot_io.serial_plant import SerialPlantError

log = logging.getLogger(__name__)

PEERS = NODE_PEERS
RESEND_S = 0.1  # s between repeats of sensors(0) during the handshake
LINGER_S = 1.0  # s to wait at the end for the recorder to confirm the final message
WAIT_SLICE_S = 0.01  # s, the longest single wait for a message (the loop re-reads the clock)


@dataclass(frozen=True)
class _Event:
    """A non-message item in the plant's inbox: a lost peer or a stop request."""

    kind: str
    detail: str


class PlantNode(Node):
    name = "plant"

    def __init__(self, bus: Bus, cfg: RunConfig, plant: PybulletPlant | None = None) -> None:
        super().__init__(bus, cfg)
        self.status_key = PLANT_STATUS_KEY
        ep = cfg.episode
        self._own_plant = plant is None
        self.plant = plant or make_plant(
            cfg.run.plant,
            PlantConfig(sensor_noise=ep.sensor_noise),
            platform_limits=get_preset(DEVICE_PRESET),
        )
        self.dt = self.plant.config.control_dt
        if self.dt != CONTROL_DT:
            raise ValueError(f"plant control_dt {self.dt} s differs from the nodes' {CONTROL_DT} s")
        self.n = ep.ticks  # (self.dt is CONTROL_DT, checked above)
        self.realtime = cfg.run.mode == "realtime"
        self.late_commands = 0
        self.late_streak = 0  # late commands in a row, up to this tick
        self.longest_late = 0
        self.watchdog_ticks = round(cfg.run.watchdog / self.dt)  # 0: no watchdog
        self._lost_peer = ""  # the peer whose loss ended the run, told to the recorder
        self.late_platform = 0
        self.run_wall = 0.0  # s from the first tick to the end
        self._rng = episode_rngs(ep.seed)["sensors"]
        # The plan's contact phases decide which soles form the support zone (ground truth only;
        # built from the seed exactly as the stabilizer and gss.episode build it).
        self.targets = MotionTargets(episode_motion(ep.motion, ep.seed, ep.duration))
        self.plant_step = PlantStep(self.plant, self.targets.target(0))
        self._inbox: queue.SimpleQueue[Message | _Event] = queue.SimpleQueue()
        self.delay = ep.command_delay  # command(k) drives the step k+delay -> k+delay+1
        self._cmds: dict[int, Message] = {}  # commands received and not yet superseded
        self._plats: dict[int, Message] = {}  # platform states received and not yet used
        self._prev_plat: Message | None = None  # platform(k): its push acts during tick k
        self._started = False
        self._t_created = time.monotonic()
        self._t_run = 0.0
        self._sent: tuple[bytes, bytes] = (b"", b"")
        self._resend_at = 0.0
        self._recorder_ack = -1
        self._sbuf = SENSORS.zeros()
        self._tbuf = TRUTH.zeros()

    # -- start-up ---------------------------------------------------------------------------
    def start(self) -> None:
        self.subscribe(COMMAND.key, self._inbox.put, expect=lambda: self.tick)
        self.subscribe(
            PLATFORM.key, self._inbox.put, expect=lambda: self.tick + 1, ahead=PLATFORM_AHEAD
        )
        self.subscribe(status_key("recorder"), self._on_recorder_status)
        self.peers = Peers(self.bus, lambda name: self._inbox.put(_Event("lost", name)))
        self._handles.append(self.peers)
        super().start()

    @property
    def started(self) -> bool:
        """Whether tick 0 has been published."""
        return self._started

    def stop(self, reason: str) -> None:
        super().stop(reason)
        self._inbox.put(_Event("stop", reason))  # SimpleQueue.put is reentrant: signal-safe

    def poll(self, timeout: float) -> None:
        if self.done.is_set():
            return
        if not self._started:
            self._poll_start(timeout)
        elif self.realtime:
            self._tick_realtime()
        else:
            self._tick_lockstep()

    def _poll_start(self, timeout: float) -> None:
        if time.monotonic() >= self._next_status:
            self.publish_status()
        deadline = time.monotonic() + timeout
        while (item := self._next(deadline)) is not None:
            if not self._take(item, -1):
                return
        if self.peers.up(*PEERS) and 0 in self._plats:
            self._begin()
        elif time.monotonic() - self._t_created > self.cfg.run.start_timeout:
            missing = self.peers.missing(*PEERS) + ([] if 0 in self._plats else ["platform(0)"])
            self._end(EXIT_ABORTED, f"start-up timed out waiting for {', '.join(missing)}")

    def _begin(self) -> None:
        plat = self._plats.pop(0)
        try:
            reading = self.plant_step.reset(self._rng, plat["pose"])
        except SerialPlantError as err:  # the robot on the serial link refused or is gone
            self._end(EXIT_ABORTED, str(err))
            return
        self._prev_plat = plat
        self._started = True
        self._t_run = time.monotonic()
        self._publish_tick(reading)
        self.publish_status()

    # -- one tick ---------------------------------------------------------------------------
    def _tick_lockstep(self) -> None:
        if self._collect(self.tick):
            self._advance()

    def _tick_realtime(self) -> None:
        k = self.tick
        if k == 0:  # the handshake; the wall clock starts once it is through
            if not self._collect(0):
                return
            self._t_run = time.monotonic()
        else:
            deadline = self._t_run + k * self.dt
            while (item := self._next(deadline)) is not None:
                if not self._take(item, k):
                    return
            if not self.bus.threaded:
                time.sleep(max(0.0, deadline - time.monotonic()))
            self.late_platform += self._platform_for(k).tick != k + 1
            applied = self._applied(k)
            if applied is not None and applied.tick == k - self.delay:
                self.late_streak = 0
            elif not self._late(k, -1 if applied is None else applied.tick):
                return
        self._advance()

    def _late(self, k: int, held: int) -> bool:
        """Count tick k's late command (the plant holds command(held) instead); False = the
        watchdog ended the run."""
        self.late_commands += 1
        self.late_streak += 1
        self.longest_late = max(self.longest_late, self.late_streak)
        self.bus.publish(LATE.key, encode(LATE, k, k * self.dt, (held, self.late_streak)))
        if self.watchdog_ticks and self.late_streak > self.watchdog_ticks:
            ms = self.late_streak * self.dt * 1e3
            self._end(
                EXIT_ABORTED,
                f"watchdog: {self.late_streak} commands late in a row ({ms:.0f} ms > "
                f"run.watchdog {self.cfg.run.watchdog * 1e3:g} ms) at tick {k}; --watchdog 0 "
                "runs on and only counts them",
            )
            return False
        return True

    def _advance(self) -> None:
        truth = self._truth()
        if self.tick >= self.n or (truth.failed and self.cfg.episode.stop_on_failure):
            self._end(EXIT_OK, "")
            return
        assert self._prev_plat is not None
        plat = self._platform_for(self.tick)
        try:
            reading = self.plant_step.step(
                self._command_now(), plat["pose"], plat["vel"], plat["acc"], self._prev_plat["push"]
            )
        except SerialPlantError as err:  # disconnect, silence or a device fault: stop cleanly
            self._end(EXIT_ABORTED, str(err))
            return
        for old in range(self._prev_plat.tick + 1, plat.tick + 1):  # (all kept are newer)
            self._plats.pop(old, None)
        self._prev_plat = plat
        self.tick = self.plant.tick
        self._publish_tick(reading)
        if self.tick % PLANT_STATUS_EVERY == 0 or time.monotonic() >= self._next_status:
            # the platform node's pace, and at least every status interval the launcher's
            # heartbeat
            self.publish_status()

    def _collect(self, k: int) -> bool:
        """Wait for the command tick k needs (`_needed`) and platform(k+1); False once the
        episode was ended."""
        limit = self.cfg.run.start_timeout if k == 0 else self.cfg.run.step_timeout
        deadline = time.monotonic() + limit
        needed = self._needed(k)
        while not self._replied(k, needed):
            wait_until = min(deadline, self._next_status)  # a long wait still sends its status
            if k == 0:
                wait_until = min(wait_until, self._resend_at)
            item = self._next(wait_until)
            if item is not None:
                if not self._take(item, k):
                    return False
                continue
            self._status_if_due()
            now = time.monotonic()
            if not self.bus.threaded:  # nothing can arrive while we wait
                self._end(EXIT_ABORTED, f"nobody sent {', '.join(self._awaited(k, needed))}")
                return False
            if now >= deadline:
                self._end(
                    EXIT_ABORTED, f"no {', '.join(self._awaited(k, needed))} after {limit:g} s"
                )
                return False
            if k == 0 and now >= self._resend_at:
                for key, payload in zip((SENSORS.key, TRUTH.key), self._sent, strict=True):
                    self.bus.publish(key, payload)
                self._resend_at = now + RESEND_S
        return True

    def _platform_for(self, k: int) -> Message:
        """The platform state the step k -> k+1 moves towards: platform(k+1), or in real time,
        when that is not in by the deadline, the newest earlier one (held, as a late command)."""
        plat = self._plats.get(k + 1)
        if plat is None:
            due = [t for t in self._plats if t <= k + 1]
            plat = self._plats[max(due)] if due else self._prev_plat
        assert plat is not None
        return plat

    def _applied(self, k: int) -> Message | None:
        """The newest command that may drive the step k -> k+1 (tick <= k - delay)."""
        due = [t for t in self._cmds if t <= k - self.delay]
        return self._cmds[max(due)] if due else None

    def _command_now(self) -> Command | None:
        """(position, velocity, stance) for the step from this tick: the applied command, or
        None (the plant step holds the posture it was reset in) until the first command acts."""
        cmd = self._applied(self.tick)
        if cmd is None:
            return None
        for old in [t for t in self._cmds if t < cmd.tick]:
            del self._cmds[old]
        # the controller's contact-gated stance
        return cmd["joint_pos"], cmd["joint_vel"], STANCES[int(cmd["stance"][0])]

    def _needed(self, k: int) -> int:
        """The command tick k waits for in lock-step: command(k - delay), the one its step
        applies. At tick 0 (the handshake) command(0), which proves the stabilizer's route even
        when it acts only later, and at the last tick command(k), so the recording holds every
        command the stabilizer computed whatever the delay."""
        truth = self._truth()
        last = k >= self.n or (truth.failed and self.cfg.episode.stop_on_failure)
        return k if k == 0 or last else k - self.delay

    def _replied(self, k: int, needed: int) -> bool:
        return needed in self._cmds and k + 1 in self._plats

    def _awaited(self, k: int, needed: int) -> list[str]:
        out = []
        if needed not in self._cmds:
            out.append(f"command({needed})")
        if k + 1 not in self._plats:
            out.append(f"platform({k + 1})")
        return out

    def _next(self, deadline: float) -> Message | _Event | None:
        """The next inbox item, or None once `deadline` has passed."""
        if not self.bus.threaded:
            try:
                return self._inbox.get_nowait()
            except queue.Empty:
                return None
        while True:  # in slices, re-reading the clock: no single wait outlives its deadline
            remaining = deadline - time.monotonic()
            try:
                return self._inbox.get(timeout=min(max(0.0, remaining), WAIT_SLICE_S))
            except queue.Empty:
                if remaining <= WAIT_SLICE_S:
                    return None

    def _take(self, item: Message | _Event, k: int) -> bool:
        """Keep the replies: commands up to tick k (never one from the future), platform states
        newer than the one in use (they come ahead in blocks, kept by tick); False = ended."""
        if isinstance(item, _Event):
            if item.kind == "stop":
                self._end(EXIT_STOPPED, item.detail)
                return False
            if item.detail in PEERS:
                self._lost_peer = item.detail
                self._end(EXIT_ABORTED, f"{item.detail} lost at tick {self.tick}")
                return False
            return True
        if item.spec is COMMAND:
            if item.tick <= max(k, 0) and item.tick not in self._cmds:
                self._cmds[item.tick] = item
        else:
            used = -1 if self._prev_plat is None else self._prev_plat.tick
            for row in rows_of(item, self.dt):
                if row.tick > used:
                    self._plats.setdefault(row.tick, row)
        return True

    def _truth(self) -> GroundTruth:
        """The simulator's ground truth, or for real hardware what the device reports (its
        fall verdict; every physical quantity NaN: there is no ground truth to publish)."""
        truth = self.plant.truth
        if truth is not None:
            return truth
        return device_truth(self.plant)

    def _publish_tick(self, reading: SensorReading) -> None:
        """Sensors first, so the replies are under way while the truth is packed."""
        truth = self._truth()
        sensors = encode(SENSORS, reading.tick, reading.sim_time, fill_sensors(self._sbuf, reading))
        self.bus.publish(SENSORS.key, sensors)
        truth_payload = encode(TRUTH, truth.tick, truth.sim_time, fill_truth(self._tbuf, truth))
        self.bus.publish(TRUTH.key, truth_payload)
        self._sent = (sensors, truth_payload)
        self._resend_at = time.monotonic() + RESEND_S

    # -- the end ----------------------------------------------------------------------------
    def status_values(self) -> dict[str, float]:
        return {
            "late_commands": self.late_commands,
            "ticks": self.tick,
            "rejected": self.rejected,
            "lost_peer": PEERS.index(self._lost_peer) + 1 if self._lost_peer else 0,
            "longest_late": self.longest_late,
        }

    def _on_recorder_status(self, msg: Message) -> None:
        self._recorder_ack = max(self._recorder_ack, msg.tick)

    def _end(self, code: int, reason: str) -> None:
        """Publish the final counters, let the recorder confirm them, and finish."""
        if self.done.is_set():
            return
        self.run_wall = time.monotonic() - self._t_run if self._started else 0.0
        self.publish_status()
        self.publish_status(FINAL_KEY)
        if code != EXIT_OK:
            log.warning("plant: episode aborted: %s", reason)
        if self.bus.threaded and self.peers.up("recorder"):
            # The recorder answers with tick = final tick + 1 once it has the final message.
            deadline = time.monotonic() + LINGER_S
            while self._recorder_ack <= self.tick and self.peers.up("recorder"):
                if time.monotonic() > deadline:
                    break
                time.sleep(0.005)
        self.finish(code, reason)

    def finish(self, code: int = EXIT_OK, reason: str = "") -> None:
        self.exit_code, self.reason = code, reason  # the final status is out already (_end)
        self.done.set()

    def close(self) -> None:
        super().close()
        if self._own_plant:
            self.plant.close()
