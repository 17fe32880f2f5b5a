"""Run one co-simulation episode: four node processes over Zenoh, or all four in this process.

Over Zenoh the launcher is the hub: it listens on 127.0.0.1, holds the ``launcher`` liveliness
token and starts each node as ``gss node <name> ...`` with its own loopback port and the hub on
its command line (gossip then links the nodes directly). It watches the children by pid and
stops everything within about a second of the episode's end, a node's death or Ctrl-C; children
also leave by themselves when the launcher's token or their parent disappears.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from gss.nodes import (
    EXIT_ABORTED,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_STOPPED,
    FINAL_KEY,
    LAUNCHER,
    NODE_NAMES,
    PLANT_STATUS_KEY,
    Peers,
    make_node,
    reason_file,
)
from gss.recording.layout import VIEWER_ENV, episode_file, refuse_overwrite
from gss.run_config import RunConfig
from gss.schema import Message
from gss.transport.bus import Bus, TypedSubscriber

log = logging.getLogger(__name__)

START_ORDER = ("recorder", "plant", "stabilizer", "platform")  # the recorder hears everyone
DEATH_GRACE_S = 0.5  # s the others get to stop by themselves after a node died
TERM_GRACE_S = 0.35  # s between SIGTERM and SIGKILL
# s the recorder gets after SIGTERM: it closes the user's recording and writes the summary, which
# on a loaded machine took longer than the other nodes' grace (the summary lost its cause)
RECORDER_TERM_GRACE_S = 3.0
END_GRACE_S = 3.0  # s the others get to finish after the plant ended the episode
# s without a status from a running plant after which it counts as hung (its liveliness token
# can outlive a blocked main thread); it sends one at least every run.status_interval
STALL_S = 10.0
MIN_CPU_TICKS = 20  # fewer ticks say more about the start-up than about a tick's CPU
EXIT_INTERRUPTED = 130

Progress = Callable[[int, int], None]
Notice = Callable[[str], None]  # what the launcher waits for; "" once the episode runs


@dataclass
class LaunchResult:
    """What a launch produced and how it ended."""

    recording: Path
    summary: dict[str, Any]
    exit_code: int
    wall_s: float
    run_s: float  # s from the first tick to the last
    ticks: int
    messages: list[str] = field(default_factory=list)
    dead_node: str | None = None
    # the stabilizer's compute per tick, ms (median, p99): its node's own figure
    compute_ms: tuple[float, float] | None = None
    # CPU ms per tick of each process over the run, every thread counted (Zenoh runs: one entry
    # per node and the launcher; in-process: one for the whole process). On a machine with
    # fewer free cores than their sum needs, the sum over the cores bounds the lock-step rate.
    cpu_ms: dict[str, float] = field(default_factory=dict)

    @property
    def ticks_per_s(self) -> float:
        return self.ticks / self.run_s if self.run_s > 0 else float("nan")


def resolve_out(cfg: RunConfig) -> RunConfig:
    """Fix the output folder now, so every node writes under the same run."""
    if cfg.run.out:
        return cfg
    out = Path("recordings") / time.strftime("run-%Y%m%d-%H%M%S")
    return replace(cfg, run=replace(cfg.run, out=str(out)))


def launch(
    cfg: RunConfig,
    progress: Progress | None = None,
    viewer_url: str | None = None,
    notice: Notice | None = None,
) -> LaunchResult:
    """Run the episode ``cfg`` describes on the bus it names; the recording goes to run.out.

    With ``viewer_url`` (a rerun viewer's gRPC URL) the recorder also streams the recording
    there while it runs, with the same layout as the file. ``notice`` hears which nodes the
    start-up still waits for.
    """
    cfg = resolve_out(cfg)
    preflight(cfg)
    try:
        Path(cfg.run.out).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create the run folder {cfg.run.out}: {err}") from None
    with _viewer_env(viewer_url):
        if cfg.run.bus == "inprocess":
            return run_inprocess(cfg, progress)
        return run_processes(cfg, progress, notice)


def preflight(cfg: RunConfig) -> None:
    """Check all that can be checked before a node starts (config, earlier recording, model
    file, serial ports), so a bad argument fails at once with its own cause rather than as a
    node that died seconds later."""
    from gss.episode.factory import check_controller_ready
    from robot_io.plants import check_serial_ports

    cfg.validate()
    refuse_overwrite(episode_file(cfg.run.out, cfg.episode.seed), cfg.run.overwrite)
    try:
        check_controller_ready(cfg.episode.controller)
    except ValueError as err:
        raise ValueError(f"episode.controller: {err}") from None
    check_serial_ports(cfg.run.plant)


@contextmanager
def _viewer_env(url: str | None) -> Iterator[None]:
    """The recorder (in this process or a child) reads the live viewer's URL from VIEWER_ENV."""
    old = os.environ.get(VIEWER_ENV)
    if url:
        os.environ[VIEWER_ENV] = url
    try:
        yield
    finally:
        if url:
            if old is None:
                os.environ.pop(VIEWER_ENV, None)
            else:
                os.environ[VIEWER_ENV] = old


class _Watch:
    """Follows the plant's status messages: progress and the ticks-per-second clock."""

    def __init__(
        self, bus: Bus, progress: Progress | None, n: int, notice: Notice | None = None
    ) -> None:
        self.progress, self.n, self.notice = progress, n, notice
        self.peers = Peers(bus) if notice is not None else None
        self._said: str | None = None
        self.tick = 0
        self.first: tuple[int, float] | None = None
        self.first_cpu = 0.0  # this process's CPU seconds when the first tick was heard
        self.last: tuple[int, float] | None = None
        self.final: Message | None = None
        self.heard_at: float | None = None  # when the plant's last status arrived
        self.stalled_at: int | None = None  # the tick a hung plant stopped at
        self._subs = [
            TypedSubscriber(bus, PLANT_STATUS_KEY, self._on_status, name=LAUNCHER),
            TypedSubscriber(bus, FINAL_KEY, self._on_final, name=LAUNCHER),
        ]

    def _on_status(self, msg: Message) -> None:
        now = time.monotonic()
        self.heard_at = now
        if msg.tick > 0 and self.first is None:
            self.first, self.first_cpu = (msg.tick, now), time.process_time()
        if msg.tick > 0:
            self.last = (msg.tick, now)
        self.tick = max(self.tick, msg.tick)

    def _on_final(self, msg: Message) -> None:
        self._on_status(msg)
        self.final = msg

    def update(self) -> None:
        if self.progress is not None:
            self.progress(self.tick, self.n)
        if self.notice is not None:
            self._tell()

    def _tell(self) -> None:
        """Say, once per change, which nodes the start-up still waits for."""
        assert self.peers is not None and self.notice is not None
        text = ""
        if self.tick == 0:
            missing = self.peers.missing(*START_ORDER)
            names = ", ".join(missing)
            text = f"waiting for {names} to start" if missing else "waiting for the first tick"
        if text != self._said:
            self._said = text
            self.notice(text)

    def stalled(self, limit: float) -> bool:
        """Whether the running plant has sent nothing for `limit` s."""
        if self.first is None or self.final is not None or self.heard_at is None:
            return False
        return time.monotonic() - self.heard_at > limit

    def cpu_ms_per_tick(self) -> float | None:
        """This process's CPU ms per tick since the first tick it heard of."""
        if self.first is None or self.last is None or self.last[0] == self.first[0]:
            return None
        return 1e3 * (time.process_time() - self.first_cpu) / (self.last[0] - self.first[0])

    def run_s(self) -> tuple[int, float]:
        if self.first is None or self.last is None or self.last[0] == self.first[0]:
            return self.tick, 0.0
        ticks = self.last[0] - self.first[0]
        return self.tick, (self.last[1] - self.first[1]) * self.tick / ticks

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        if self.peers is not None:
            self.peers.undeclare()


# -- one process --------------------------------------------------------------------------------
def run_inprocess(cfg: RunConfig, progress: Progress | None = None) -> LaunchResult:
    """The same four nodes on the synchronous in-process bus, in this thread."""
    from gss.transport.inprocess import InProcessBus

    t0 = time.monotonic()
    bus = InProcessBus()
    nodes: dict[str, Any] = {}
    code, messages = EXIT_OK, []
    try:
        for name in START_ORDER:
            nodes[name] = make_node(name, bus, cfg)
        watch = _Watch(bus, progress, nodes["plant"].n)
        for name in START_ORDER:
            nodes[name].start()
        plant, recorder = nodes["plant"], nodes["recorder"]
        cpu0 = time.process_time()
        try:
            while not all(node.done.is_set() for node in nodes.values()):
                for node in nodes.values():
                    if not node.done.is_set():
                        node.poll(0.0)
                if not plant.started or plant.done.is_set():
                    time.sleep(0.001)  # waiting for the recorder's writer thread
                elif plant.tick % 20 == 0:
                    watch.update()
        except KeyboardInterrupt:
            recorder.stop("interrupted")
            code = EXIT_INTERRUPTED
            messages.append("interrupted")
        watch.update()
        if plant.exit_code == EXIT_ABORTED:
            code = EXIT_FAILED
            messages.append(f"plant aborted the episode: {plant.reason}")
        run_s, ticks = plant.run_wall, plant.tick
        cpu = {}
        if ticks >= MIN_CPU_TICKS:
            cpu = {"in-process": 1e3 * (time.process_time() - cpu0) / ticks}
    finally:
        for node in reversed(list(nodes.values())):
            node.close()
        bus.close()
    summary = dict(nodes["recorder"].summary)
    if nodes["plant"].exit_code == EXIT_ABORTED and nodes["plant"].reason:
        summary["aborted"] = nodes["plant"].reason  # its own reason, not the peer it missed
    return LaunchResult(
        nodes["recorder"].path,
        summary,
        code,
        time.monotonic() - t0,
        run_s,
        ticks,
        messages,
        compute_ms=nodes["stabilizer"].compute_ms(),
        cpu_ms=cpu,
    )


# -- four processes -----------------------------------------------------------------------------
def node_argv(
    name: str, config: Path, listen: list[str], connect: list[str], parent_pid: int
) -> list[str]:
    """The command line of one node process: ``... gss node <name> ...`` so ``ps`` tells them
    apart."""
    script = Path(sys.executable).with_name("gss")
    head = [sys.executable, str(script)] if script.exists() else [sys.executable, "-m", "gss.cli"]
    argv = [*head, "node", name, "--config", str(config), "--parent-pid", str(parent_pid)]
    argv += ["--launcher-token", LAUNCHER]
    for ep in listen:
        argv += ["--listen", ep]
    for ep in connect:
        argv += ["--connect", ep]
    return argv


class Supervisor:
    """The node processes this launcher started, by pid; stops them and reaps them."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}
        self.exited: dict[str, int] = {}

    def spawn(self, name: str, argv: list[str]) -> subprocess.Popen:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        reason_file(self.log_dir.parent, name).unlink(missing_ok=True)  # an earlier run's
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with open(self.log_dir / f"{name}.log", "wb") as out:
            proc = subprocess.Popen(
                argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=env, start_new_session=True,  # Ctrl-C reaches the launcher, which decides
            )  # fmt: skip
        self.procs[name] = proc
        return proc

    def poll(self) -> list[str]:
        """Names of the children that exited since the last call."""
        new = []
        for name, proc in self.procs.items():
            if name not in self.exited and proc.poll() is not None:
                self.exited[name] = proc.returncode
                new.append(name)
        return new

    def running(self) -> list[str]:
        self.poll()
        return [n for n in self.procs if n not in self.exited]

    def wait_all(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self.running():
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def signal(self, names: list[str], sig: int) -> None:
        for name in names:
            proc = self.procs[name]
            if proc.poll() is None:
                try:
                    os.kill(proc.pid, sig)
                except ProcessLookupError:
                    pass

    def stop_all(self, grace: float) -> None:
        """Let the children finish for ``grace`` s, then SIGTERM, then SIGKILL; reap all. The
        recorder is killed last, once it has had RECORDER_TERM_GRACE_S to close its files."""
        if not self.wait_all(grace):
            self.signal(self.running(), signal.SIGTERM)
            if not self.wait_all(TERM_GRACE_S):
                self.signal([n for n in self.running() if n != "recorder"], signal.SIGKILL)
                if not self.wait_all(RECORDER_TERM_GRACE_S - TERM_GRACE_S):
                    self.signal(self.running(), signal.SIGKILL)
        for name, proc in self.procs.items():
            proc.wait()
            self.exited.setdefault(name, proc.returncode)

    def reason(self, name: str) -> str:
        """The line node ``name`` left on why it ended ("" if none)."""
        try:
            return reason_file(self.log_dir.parent, name).read_text().strip()
        except OSError:
            return ""

    def log_tail(self, name: str, lines: int = 8) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])


def describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


def run_processes(
    cfg: RunConfig, progress: Progress | None = None, notice: Notice | None = None
) -> LaunchResult:
    """Four ``gss node`` processes over Zenoh on 127.0.0.1, supervised by pid."""
    from gss.transport.zenoh_bus import ZenohBus, free_ports, loopback_endpoint

    t0 = time.monotonic()
    out = Path(cfg.run.out)
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / "config.toml"
    config_path.write_text(cfg.to_toml())
    ports = free_ports(len(NODE_NAMES) + 1)
    hub = loopback_endpoint(cfg.zenoh.hub_port or ports[-1])
    messages: list[str] = []
    code, dead = EXIT_OK, None
    sup = Supervisor(out / "logs")
    with ZenohBus(listen=[hub], lease_s=cfg.zenoh.lease) as bus:
        bus.declare_liveliness(LAUNCHER)
        ep = cfg.episode
        ticks = ep.ticks
        watch = _Watch(bus, progress, ticks, notice)
        try:
            for name, port in zip(START_ORDER, ports, strict=False):
                argv = node_argv(name, config_path, [loopback_endpoint(port)], [hub], os.getpid())
                sup.spawn(name, argv)
            code, dead = _supervise(sup, watch, messages)
        except KeyboardInterrupt:
            code = EXIT_INTERRUPTED
            messages.append("interrupted: stopping the nodes")
            sup.signal([n for n in ("plant",) if n in sup.procs], signal.SIGTERM)  # ends cleanly
            sup.stop_all(DEATH_GRACE_S)
        finally:
            if sup.running():
                sup.stop_all(0.0)
            watch.update()
            watch.close()
    ticks, run_s = watch.run_s()
    summary = _read_summary(out, cfg, watch)
    cause = real_cause(sup, dead)
    if watch.stalled_at is not None:
        cause = f"plant stalled at tick {watch.stalled_at}: no status for {STALL_S:g} s"
    if cause and (code != EXIT_OK or summary.get("aborted")):
        summary["aborted"] = cause  # the recorder only saw which peer went; this is why
    if summary.get("aborted") and code == EXIT_OK:
        code = EXIT_FAILED
    rec = episode_file(out, cfg.episode.seed)
    compute = _compute_ms(sup.log_tail("stabilizer", 2))
    named = ("plant", "stabilizer", "recorder", "platform")  # (START_ORDER's names)
    cpu: dict[str, float] = {}
    if ticks >= MIN_CPU_TICKS:
        cpu = {n: 1e3 * s / ticks for n in named if (s := _loop_cpu(sup.log_tail(n, 2)))}
        if (own := watch.cpu_ms_per_tick()) is not None:
            cpu[LAUNCHER] = own
    return LaunchResult(
        rec, summary, code, time.monotonic() - t0, run_s, ticks, messages, dead, compute, cpu
    )


def _compute_ms(log: str) -> tuple[float, float] | None:
    """The stabilizer's "compute median X ms p99 Y ms" from its last log line."""
    found = re.search(r"compute median ([\d.na]+) ms p99 ([\d.na]+) ms", log)
    return (float(found[1]), float(found[2])) if found else None


def _loop_cpu(log: str) -> float | None:
    """A node's "loop cpu X s" (its exit line, gss.commands.node_cmd) from its log."""
    found = re.search(r"loop cpu ([\d.]+) s", log)
    return float(found[1]) if found else None


def _supervise(sup: Supervisor, watch: _Watch, messages: list[str]) -> tuple[int, str | None]:
    """Wait for the episode's end or a node's death, then stop everything.

    A node that exits with 0 or EXIT_STOPPED is not a death (the stabilizer and the platform
    leave on the final message, maybe before the plant does); if it leaves early the plant sees
    its token go and aborts, which ends the episode here.
    """
    while True:
        sup.poll()
        rc = sup.exited.get("plant")
        if rc == EXIT_OK:
            sup.stop_all(END_GRACE_S)
            return _after_end(sup, messages), None
        dead = [n for n, c in sup.exited.items() if c not in (EXIT_OK, EXIT_ABORTED, EXIT_STOPPED)]
        if dead:
            name = dead[0]
            rc = sup.exited[name]
            messages.append(f"node {name} (pid {sup.procs[name].pid}) died ({describe_exit(rc)})")
            tail = sup.log_tail(name) if rc > 0 else ""
            if tail:
                messages.append(f"last lines of {name}'s log:\n{tail}")
            sup.stop_all(DEATH_GRACE_S)
            return EXIT_FAILED, name
        if rc is not None:
            # A node stopped from outside (SIGTERM) before the plant is why the plant aborted.
            gone = [n for n, c in sup.exited.items() if n != "plant" and c == EXIT_STOPPED]
            for name in gone:
                messages.append(f"node {name} (pid {sup.procs[name].pid}) was stopped")
            messages.append(f"plant stopped the episode ({describe_exit(rc)})")
            tail = sup.log_tail("plant")  # it names the peer it lost or the time-out it hit
            if tail:
                messages.append(f"last lines of plant's log:\n{tail}")
            sup.stop_all(DEATH_GRACE_S)
            return EXIT_FAILED, gone[0] if gone else None
        watch.update()
        if watch.stalled(STALL_S):
            watch.stalled_at = watch.tick
            messages.append(
                f"the plant stalled: no status for {STALL_S:g} s after tick {watch.tick}"
            )
            sup.signal(["plant"], signal.SIGTERM)
            sup.stop_all(DEATH_GRACE_S)
            return EXIT_FAILED, None
        time.sleep(0.02)


def real_cause(sup: Supervisor, dead: str | None) -> str | None:
    """Why the episode ended early, from the nodes' own accounts: the node that died, or the
    plant's reason for stopping (a lost serial link, a time-out, the peer it lost)."""
    if dead is not None:
        rc = sup.exited.get(dead, 0)
        how = "was stopped" if rc == EXIT_STOPPED else f"died ({describe_exit(rc)})"
        reason = sup.reason(dead)
        return f"{dead} {how}" + (f": {reason}" if reason else "")
    if sup.exited.get("plant") == EXIT_ABORTED:
        return sup.reason("plant") or None
    return None


def _after_end(sup: Supervisor, messages: list[str]) -> int:
    bad = {n: rc for n, rc in sup.exited.items() if rc not in (EXIT_OK, EXIT_STOPPED)}
    for name, rc in bad.items():
        messages.append(f"node {name} ended badly ({describe_exit(rc)})")
    return EXIT_FAILED if bad else EXIT_OK


def _read_summary(out: Path, cfg: RunConfig, watch: _Watch) -> dict[str, Any]:
    import json

    path = out / f"episode_{cfg.episode.seed:06d}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        ticks, _ = watch.run_s()
        return {"success": None, "aborted": "the recorder wrote no summary", "ticks": ticks}


def install_interrupt_handlers() -> None:
    """Ctrl-C and SIGTERM raise KeyboardInterrupt in the launcher, which then stops its children
    (SIGINT explicitly too: a shell's background job would otherwise inherit it ignored)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.default_int_handler)
