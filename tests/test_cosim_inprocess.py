"""The co-simulation nodes on the in-process bus: same physics as gss run, lock-step protocol,
aborts, rejects, real-time pacing and the recorder's file."""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import pytest

from gss import schema
from gss.cosim.launch import launch
from gss.data.npz_episode import NpzEpisodeWriter
from gss.data.recordings import load_recording
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.episode.steps import StabilizerStep
from gss.nodes import (
    EXIT_ABORTED,
    EXIT_OK,
    PLANT_STATUS_KEY,
    PLATFORM_BLOCK,
    PLATFORM_LEAD,
)
from gss.nodes.plant_node import PlantNode
from gss.nodes.platform_node import PlatformNode
from gss.nodes.recorder_node import RecorderNode
from gss.nodes.stabilizer_node import StabilizerNode
from gss.run_config import RunConfig
from gss.schema import (
    COMMAND,
    HEADER,
    PLATFORM,
    SENSORS,
    STABILIZER,
    STATUS,
    TRUTH,
    decode,
    encode,
    rows_of,
)
from gss.timeline import COMMAND_DELAY
from gss.transport.inprocess import InProcessBus
from robot_io.kinematics import RobotKinematics, standing_posture
from robot_io.pybullet_plant import PybulletPlant


def _cfg(tmp_path, **values) -> RunConfig:
    base = {"run__bus": "inprocess", "run__out": str(tmp_path), "episode__duration": 1.0}
    return RunConfig().with_values(**{**base, **values})


def _streams(result) -> dict:
    return load_recording(result.recording)


def _one_process_sensors(
    seed: int,
    duration: float,
    impact: str,
    controller: str,
    motion: str = "double",
    command_delay: int = COMMAND_DELAY,
) -> np.ndarray:
    """The same episode through gss.episode's one-process runner: no bus, no nodes."""
    res = run_episode(
        EpisodeSpec(
            "table9-row1",
            seed,
            duration,
            impact,
            controller=controller,
            motion=motion,
            command_delay=command_delay,
        ),
        estimate=False,
    )
    sig = res.signals
    return np.concatenate(
        [sig["joint_pos"], sig["gyro"], sig["accel"], sig["ft"].reshape(len(sig["ft"]), 12)], axis=1
    )


@pytest.mark.parametrize(
    "controller, motion, delay",
    [("fixed", "double", 1), ("TB2", "stepping", 1), ("TB2", "single", 0)],
)
def test_same_physics_as_the_one_process_runner(tmp_path, controller, motion, delay):
    """The four nodes reproduce gss.episode's one-process episode bit for bit, whichever
    tick the commands act at."""
    cfg = _cfg(
        tmp_path,
        episode__seed=5,
        episode__impact="push",
        episode__duration=1.5,
        episode__controller=controller,
        episode__motion=motion,
        episode__command_delay=delay,
    )
    result = launch(cfg)
    assert result.exit_code == 0 and result.summary["success"] is True
    sensors = _streams(result)[SENSORS.key]
    ref = _one_process_sensors(5, 1.5, "push", controller, motion, delay)
    assert sensors.data.tobytes() == ref.tobytes()
    assert np.array_equal(sensors.sim_time, np.arange(len(ref)) * 0.005)


def test_recording_has_every_tick_with_schema_columns(tmp_path):
    result = launch(_cfg(tmp_path, episode__seed=2))
    n = 200
    rec = _streams(result)
    for spec, ticks in (
        (SENSORS, np.arange(n + 1)),
        (TRUTH, np.arange(n + 1)),
        (COMMAND, np.arange(n + 1)),
        (PLATFORM, np.arange(n + 2)),  # up to platform(n+1): the last tick + 1
    ):
        stream = rec[spec.key]
        assert stream.columns == spec.names()
        assert np.array_equal(stream.ticks, ticks), spec.key
        assert np.array_equal(stream.sim_time, ticks * 0.005)
        assert stream.data.shape == (ticks.size, spec.size)
    np.testing.assert_allclose(
        rec[COMMAND.key].field("joint_pos")[0],
        standing_posture(RobotKinematics.default()),
        atol=1e-12,
    )
    summary = json.loads(result.recording.with_suffix(".json").read_text())
    assert summary["ticks"] == n and summary["success"] is True and summary["aborted"] is None
    assert summary["seed"] == 2 and summary["controller"] == "fixed"
    assert summary["preset"] == "table9-row1" and summary["late_commands"] == 0
    assert summary["config"]["episode"]["seed"] == 2
    assert set(summary["rejected"]) == {"plant", "platform", "stabilizer", "recorder"}
    assert result.ticks == n


def test_a_fall_ends_the_episode_with_failure_time_and_reason(tmp_path):
    class Collapse(StabilizerStep):
        """Straighten one leg and fold the other: the robot tips over."""

        def step(self, reading, pose, vel, acc):
            out = super().step(reading, pose, vel, acc)
            out.pos = out.pos.copy()
            out.pos[:6] = 0.0
            out.pos[9] = 2.0
            return out

    bus = InProcessBus()
    cfg = _cfg(tmp_path, episode__duration=6.0)
    nodes = _nodes(bus, cfg, step=Collapse(cfg.episode))
    _run(nodes)
    summary = nodes["recorder"].summary
    assert summary["success"] is False and summary["aborted"] is None
    assert 0 < summary["failure_time"] < 6.0 and summary["failure_reason"]
    assert summary["ticks"] == round(summary["failure_time"] / 0.005)
    assert nodes["plant"].exit_code == EXIT_OK


def _nodes(bus, cfg, step=None, skip=()) -> dict:
    nodes = {"recorder": RecorderNode(bus, cfg), "plant": PlantNode(bus, cfg)}
    if "stabilizer" not in skip:
        nodes["stabilizer"] = StabilizerNode(bus, cfg, step)
    nodes["platform"] = PlatformNode(bus, cfg)
    for node in nodes.values():
        node.start()
    return nodes


def _run(nodes, timeout=60.0) -> None:
    deadline = time.monotonic() + timeout
    try:
        while not all(n.done.is_set() for n in nodes.values()):
            assert time.monotonic() < deadline, "episode did not end"
            for n in nodes.values():
                n.poll(0.0)
            time.sleep(0.0005)
    finally:
        for n in reversed(list(nodes.values())):
            n.close()


def test_the_platform_sends_its_table_ahead_in_blocks_paced_by_the_plant(tmp_path):
    """Whole tick-aligned blocks up to the plant's reported tick + 1 + PLATFORM_LEAD, each once;
    the first blocks repeat until the plant reports a tick past 0 (the handshake); a status far
    from the plant's pace is rejected; nothing past the episode's last tick + 1 is sent, and
    that state holds the table's last sample."""
    bus = InProcessBus()
    cfg = _cfg(tmp_path, episode__duration=1.0)  # 200 ticks
    node = PlatformNode(bus, cfg)
    got: list[tuple[int, int]] = []  # (first tick, rows) of each block

    def on_block(key: str, payload: bytes) -> None:
        msg = decode(payload, PLATFORM)
        got.append((msg.tick, len(rows_of(msg, 0.005))))

    bus.subscribe(PLATFORM.key, on_block)
    node.start()
    first = [(0, 20), (20, 20), (40, 20)]
    assert PLATFORM_BLOCK == 20 and PLATFORM_LEAD == 40 and got == first

    def plant(k: int) -> None:
        bus.publish_msg(STATUS, k, k * 0.005, STATUS.zeros(), key=PLANT_STATUS_KEY)

    got.clear()
    plant(0)  # the plant is up but has not stepped: the first blocks go out again
    node.poll(0.0)
    assert got == first
    got.clear()
    plant(20)  # tick 20 + 1 + 40 = 61 is due: block 60..79
    node.poll(0.0)  # (no repeats once the plant is past tick 0)
    assert got == [(60, 20)]
    got.clear()
    for k in range(21, 39):
        plant(k)
    assert got == []
    plant(39)  # 39 + 1 + 40 = 80 is due
    assert got == [(80, 20)]
    got.clear()
    plant(10**6)  # far from the plant's pace: rejected, nothing sent
    assert got == [] and node.rejected == 1
    for k in range(40, 201, 20):
        plant(k)
    assert got == [(100, 20), (120, 20), (140, 20), (160, 20), (180, 20), (200, 2)]
    rows = node._rows
    assert len(rows) == 201  # ticks 0..200: platform(201) holds the last sample
    node.close()


def test_the_plant_keeps_platform_states_that_came_ahead(tmp_path):
    """Rows of blocks published ahead wait in the plant by tick: the step k -> k+1 moves towards
    platform(k+1), whatever came after it; rows it has used are not taken again
    (test_same_physics_as_the_one_process_runner runs the whole protocol with the blocks)."""
    plant = PlantNode(InProcessBus(), _cfg(tmp_path))
    table = np.arange(8.0)[:, None] * np.ones(PLATFORM.size)

    def block(first: int, last: int):
        data = table[first : last + 1]
        return decode(encode(PLATFORM, first, first * 0.005, data), PLATFORM)

    plant._take(block(3, 7), -1)  # in any order
    plant._take(block(0, 2), -1)
    plant._prev_plat = plant._plats.pop(0)
    assert sorted(plant._plats) == [1, 2, 3, 4, 5, 6, 7]
    assert plant._platform_for(0).tick == 1 and plant._platform_for(2).tick == 3
    assert np.array_equal(plant._platform_for(2)["pose"], np.full(6, 3.0))
    del plant._plats[3]
    assert plant._platform_for(2).tick == 2  # (real time: not in, the newest earlier one)
    plant._prev_plat = plant._plats.pop(1)
    plant._take(block(0, 2), 1)  # a repeated block: only the rows after the one in use
    assert 0 not in plant._plats and 1 not in plant._plats
    plant.close()


def test_a_missing_peer_aborts_the_start(tmp_path):
    cfg = _cfg(tmp_path).with_values(run__start_timeout=0.3)
    nodes = _nodes(InProcessBus(), cfg, skip=("stabilizer",))
    _run(nodes)
    plant = nodes["plant"]
    assert plant.exit_code == EXIT_ABORTED and "stabilizer" in plant.reason
    assert not plant.started
    assert nodes["recorder"].summary["success"] is None


def test_a_missing_reply_aborts_the_lock_step(tmp_path):
    """A NaN command is never sent; the plant then aborts instead of stepping without it."""

    class NanAt50(StabilizerStep):
        def step(self, reading, pose, vel, acc):
            out = super().step(reading, pose, vel, acc)
            if reading.tick == 50:
                out.pos = out.pos.copy()
                out.pos[0] = np.nan
            return out

    cfg = _cfg(tmp_path)
    nodes = _nodes(InProcessBus(), cfg, step=NanAt50(cfg.episode))
    _run(nodes)
    plant = nodes["plant"]
    assert plant.exit_code == EXIT_ABORTED and "command(50)" in plant.reason
    # command(50) drives the step 51 -> 52 (commands act one tick late): the plant stops there
    assert plant.tick == 50 + plant.delay == 51 and nodes["stabilizer"].bad_commands == 1
    summary = nodes["recorder"].summary
    assert summary["aborted"] and summary["success"] is None and summary["ticks"] == 51
    assert load_recording(nodes["recorder"].path)[COMMAND.key].ticks[-1] == 51


def _malformed(spec) -> list[bytes]:
    good = encode(spec, 3, 0.015, spec.zeros())
    nan = HEADER.pack(schema.MAGIC, schema.SCHEMA_VERSION, spec.type_id, 0, 3, 0.015)
    other = SENSORS if spec is not SENSORS else COMMAND
    return [
        b"",
        b"\x80\x04\x95 not a pickle",
        b"XX" + good[2:],
        good[:-8],
        encode(other, 3, 0.015, other.zeros()),
        nan + np.full(spec.size, np.nan).tobytes() if spec.finite_required else good[:5],
    ]


def test_malformed_messages_are_rejected_and_change_nothing(tmp_path):
    clean = launch(_cfg(tmp_path / "clean"))
    bus = InProcessBus()
    cfg = _cfg(tmp_path / "dirty")
    nodes = _nodes(bus, cfg)
    topics = (SENSORS.key, COMMAND.key, PLATFORM.key, TRUTH.key, STATUS.key)
    bad = {key: _malformed(schema.spec_for_key(key)) for key in topics}

    def inject(msg):  # between the plant's sensors and the replies, every 25 ticks
        if msg.tick % 25 == 0:
            for key, payloads in bad.items():
                for payload in payloads:
                    bus.publish(key, payload)

    from gss.transport.bus import TypedSubscriber

    TypedSubscriber(bus, SENSORS, inject)
    _run(nodes)
    summary = nodes["recorder"].summary
    rounds = 201 // 25 + 1
    assert summary["success"] is True and summary["ticks"] == 200
    assert summary["rejected"]["plant"] == 2 * 6 * rounds  # command and platform topics
    assert summary["rejected"]["stabilizer"] == 2 * 6 * rounds  # sensors and platform topics
    assert summary["rejected"]["platform"] == 6 * rounds
    assert summary["rejected"]["recorder"] == 5 * 6 * rounds
    a, b = load_recording(clean.recording), load_recording(nodes["recorder"].path)
    for key in (SENSORS.key, COMMAND.key, PLATFORM.key, TRUTH.key):
        assert np.array_equal(a[key].data, b[key].data) and np.array_equal(
            a[key].ticks, b[key].ticks
        )


def test_realtime_in_process_keeps_the_wall_clock(tmp_path):
    """Real time paces the ticks by the wall clock: 0.5 s of simulation never takes less than
    0.5 s. No upper bound and no count of late commands is asserted: both depend on how busy
    the machine is (late commands are defined and counted, docs/timing.md)."""
    cfg = _cfg(tmp_path, run__mode="realtime", episode__duration=0.5)
    result = launch(cfg)
    assert result.summary["success"] is True and result.summary["mode"] == "realtime"
    assert result.run_s >= 0.5 - 0.005  # the first step starts the clock
    assert 0 <= result.summary["late_commands"] <= result.summary["ticks"]


def test_the_writer_is_an_interface(tmp_path):
    class Memory:
        def __init__(self):
            self.rows, self.flushes, self.summary = [], 0, None

        def write(self, key, tick, sim_time, values):
            self.rows.append((key, tick, sim_time, np.array(values)))

        def flush(self, summary=None):
            self.flushes += 1

        def close(self, summary):
            self.summary = summary

    bus = InProcessBus()
    cfg = _cfg(tmp_path, episode__duration=0.2)
    writer = Memory()
    nodes = {"recorder": RecorderNode(bus, cfg, writer), "plant": PlantNode(bus, cfg)}
    nodes["stabilizer"] = StabilizerNode(bus, cfg)
    nodes["platform"] = PlatformNode(bus, cfg)
    for node in nodes.values():
        node.start()
    _run(nodes)
    sensors = [r for r in writer.rows if r[0] == SENSORS.key]
    assert [r[1] for r in sensors] == list(range(41))
    assert writer.summary["success"] is True and not list(tmp_path.glob("episode_000000.*"))


def test_npz_writer_is_readable_after_every_flush(tmp_path):
    path = tmp_path / "e.npz"
    w = NpzEpisodeWriter(path)
    for k in range(3):
        w.write(COMMAND.key, k, k * 0.005, np.full(COMMAND.size, float(k)))
    w.flush({"provisional": True})
    assert load_recording(path)[COMMAND.key].ticks.tolist() == [0, 1, 2]
    w.write(COMMAND.key, 3, 0.015, np.full(COMMAND.size, 3.0))
    w.write("sim/status/plant", 3, 0.015, np.zeros(STATUS.size))
    w.close({"provisional": False})
    rec = load_recording(path)
    assert rec[COMMAND.key].data[:, 0].tolist() == [0, 1, 2, 3]
    assert rec["sim/status/plant"].columns == STATUS.names()
    assert json.loads(path.with_suffix(".json").read_text()) == {"provisional": False}


def test_stabilizer_step_reads_sensor_messages_and_records_the_tick():
    """The stabilizer node's step turns sensor and platform messages into the command the
    one-process runner computes from the same reading, with the tick's transition data."""
    from gss.episode.factory import make_controller
    from gss.nodes.readings import fill_sensors, sensor_reading
    from gss.nodes.stabilizer_node import fill_record

    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        make_controller("nope")
    with PybulletPlant() as plant:
        r = plant.reset(np.random.default_rng(0))
        sensors = decode(encode(SENSORS, 0, 0.0, fill_sensors(SENSORS.zeros(), r)))
        back = sensor_reading(sensors)
        assert all(np.array_equal(getattr(back, f), getattr(r, f)) for f in ("joint_pos", "ft"))
        step = StabilizerStep(EpisodeSpec(controller="fixed"))
        step.reset(np.random.default_rng(0))
        z = np.zeros(6)
        out = step.step(back, z, z, z)
        np.testing.assert_allclose(out.pos, plant.nominal_posture, atol=1e-12)
        record = fill_record(STABILIZER.zeros(), out)
        assert np.all(np.isfinite(record)) and out.x is not None


def test_in_process_same_seed_twice_is_identical(tmp_path):
    cfg = _cfg(tmp_path / "a", episode__seed=9, episode__impact="platform")
    a = launch(cfg)
    b = launch(replace(cfg, run=replace(cfg.run, out=str(tmp_path / "b"))))
    ra, rb = load_recording(a.recording), load_recording(b.recording)
    for key in (SENSORS.key, COMMAND.key):
        assert ra[key].data.tobytes() == rb[key].data.tobytes()
