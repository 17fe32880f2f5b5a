"""Rerun recordings: bit-exact read-back, `rerun rrd verify`, repair after a kill, live view."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import gss.nodes.recorder_node as rn
from gss.cli import main
from gss.control.reward import reward
from gss.cosim.launch import launch
from gss.data.recordings import load_recording
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.recording import layout as L
from gss.recording import viewer
from gss.recording.repair import repair, verify
from gss.recording.robot_view import RobotView
from gss.recording.rrd_reader import RecordingError, read_episode, read_raw
from gss.recording.rrd_writer import RrdEpisodeWriter, RrdWriter
from gss.run_config import RunConfig
from gss.schema import COMMAND, PLATFORM, SENSORS, STABILIZER, TRUTH, spec_for_key
from robot_io.frames import qrot
from robot_io.robot_model import load_params

GSS = Path(sys.executable).with_name("gss")


class Tee:
    """Every row the recorder writes, kept in memory, and passed on to the .rrd writer."""

    def __init__(self, inner: RrdEpisodeWriter) -> None:
        self.inner = inner
        self.rows: dict[str, list[tuple[int, float, np.ndarray]]] = {}

    def write(self, key, tick, sim_time, values):
        self.rows.setdefault(key, []).append((tick, sim_time, np.array(values)))
        self.inner.write(key, tick, sim_time, values)

    def flush(self, summary=None):
        self.inner.flush(summary)

    def close(self, summary):
        self.inner.close(summary)


def _cfg(out: Path, **values) -> RunConfig:
    base = {"run__bus": "inprocess", "run__out": str(out), "episode__duration": 1.0}
    return RunConfig().with_values(**{**base, **values})


@pytest.fixture(scope="module")
def episode_8s(tmp_path_factory):
    """An 8 s co-simulation episode (TB2, several flushes) recorded through a Tee."""
    out = tmp_path_factory.mktemp("rec8")
    cfg = _cfg(
        out,
        episode__duration=8.0,
        episode__controller="TB2",
        episode__seed=3,
    )
    tee: list[Tee] = []

    def writer(path, cfg):
        tee.append(Tee(RrdEpisodeWriter(path, name="rec8")))
        return tee[0]

    saved = rn.default_writer
    rn.default_writer = writer
    try:
        result = launch(cfg)
    finally:
        rn.default_writer = saved
    return result, tee[0]


def test_an_8s_recording_reads_back_bit_exact(episode_8s):
    result, tee = episode_8s
    assert result.summary["success"] is True and result.summary["ticks"] == 1600
    rec = load_recording(result.recording)
    assert set(tee.rows) <= set(rec)
    for key, rows in tee.rows.items():
        ticks = np.array([r[0] for r in rows], np.uint64)
        times = np.array([r[1] for r in rows])
        data = np.stack([r[2] for r in rows])
        stream = rec[key]
        assert stream.ticks.tobytes() == ticks.tobytes(), key
        assert stream.sim_time.tobytes() == times.tobytes(), key
        assert stream.data.tobytes() == data.tobytes(), key
        assert stream.columns == spec_for_key(key).names(), key
    for key, n in (
        (SENSORS.key, 1601),
        (TRUTH.key, 1601),
        (COMMAND.key, 1601),
        (STABILIZER.key, 1601),
        (PLATFORM.key, 1602),
    ):
        assert len(rec[key].ticks) == n, key
    assert verify(result.recording).ok


def test_recorder_file_gives_run_episode_signals_and_properties(episode_8s):
    result, tee = episode_8s
    props, sig = read_episode(result.recording)
    assert props["controller"] == "TB2" and props["seed"] == 3 and props["success"] is True
    assert props["source"] == "recorder" and props["package_version"] and not props["provisional"]
    assert props["recording"]["footer"] is True
    sensors = np.stack([r[2] for r in tee.rows[SENSORS.key]])
    stab = np.stack([r[2] for r in tee.rows[STABILIZER.key]])
    assert np.array_equal(sig["joint_pos"], sensors[:, SENSORS.slices["joint_pos"]])
    assert np.array_equal(sig["ft"][:, 1], sensors[:, SENSORS.slices["ft_right"]])
    assert np.array_equal(sig["x"], stab[:, STABILIZER.slices["x"]])
    assert sig["active"].dtype == np.int8 and sig["failed"].dtype == np.bool_
    assert len(sig["platform_pose"]) == len(sig["t"]) == 1601  # platform(k) of each sensors(k)
    for name in (
        "t",
        "joint_pos",
        "x",
        "active",
        "level",
        "ddtheta",
        "q",
        "theta_d",
        "reward",
        "failed",
        "command_pos",
        "command_vel",
        "platform_pose",
        "platform_vel",
        "impact",
        "zmp",
        "flip",
        "com",
    ):
        assert name in sig, name
    span = load_params().upper - load_params().lower
    ref = [
        reward(sig["theta_d"][k], sig["joint_pos"][k], span, sig["failed"][k])
        for k in range(0, 1601, 397)
    ]
    assert np.array_equal(sig["reward"][::397], ref)  # Eq. 19, gss.control.reward


def test_run_episode_save_reads_back_bit_exact(tmp_path):
    res = run_episode(EpisodeSpec(seed=1, duration=2.0, controller="TB2"))
    path = res.save(tmp_path)
    assert path.suffix == ".rrd" and json.loads(path.with_suffix(".json").read_text())["seed"] == 1
    props, sig = read_episode(path)
    assert set(sig) == set(res.signals)
    for name, v in res.signals.items():
        w = sig[name]
        assert (w.dtype, w.shape) == (v.dtype, v.shape), name
        assert w.tobytes() == v.tobytes(), name
    assert props["source"] == "run_episode" and props["controller"] == "TB2"
    rec = load_recording(path)  # the recorder's layout: schema keys and columns
    assert rec[SENSORS.key].columns == SENSORS.names()
    assert rec[COMMAND.key].ticks[-1] == len(res.signals["t"]) - 2  # no command at the end
    assert verify(path).ok
    span = load_params().upper - load_params().lower
    vec = reward(sig["theta_d"], sig["joint_pos"], span, sig["failed"])
    ref = [
        reward(a, b, span, f)
        for a, b, f in zip(sig["theta_d"], sig["joint_pos"], sig["failed"], strict=True)
    ]
    assert np.array_equal(vec, ref)


def test_many_recordings_in_one_process_stay_apart(tmp_path):
    writers = [RrdWriter(tmp_path / f"w{i}.rrd", f"w{i}", scene=False) for i in range(3)]
    for block in range(4):
        for i, w in enumerate(writers):
            ticks = np.arange(block * 10, block * 10 + 10)
            data = np.repeat(i + ticks[:, None].astype(float), COMMAND.size, axis=1)
            w.messages(COMMAND.key, ticks, ticks * 0.005, data)
    for w in writers:
        w.close()
    for i in range(3):
        stream = load_recording(tmp_path / f"w{i}.rrd")[COMMAND.key]
        assert stream.ticks.tolist() == list(range(40))
        assert np.array_equal(stream.data[:, 0], i + np.arange(40.0))
        assert verify(tmp_path / f"w{i}.rrd").ok


def _wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_a_killed_recorder_is_repaired_and_reads_up_to_the_kill(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(GSS),
            "launch",
            "--bus",
            "inprocess",
            "--duration",
            "60",
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    summary = out / "episode_000000.json"
    try:

        def far_enough():
            try:
                return json.loads(summary.read_text())["ticks"] >= 300
            except (OSError, ValueError):
                return False

        _wait(far_enough, 60, "the recorder's provisional summary")
        time.sleep(0.3)  # kill it somewhere between two blocks
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    last = json.loads(summary.read_text())
    assert last["provisional"] is True
    path = out / "episode_000000.rrd"
    assert not verify(path).ok  # no footer
    repaired = repair(path)
    assert verify(repaired).ok and (out / "episode_000000.rrd.orig").exists()
    props, sig = read_episode(repaired)
    n = len(sig["t"])
    assert n > last["ticks"]  # every tick the last summary counted, and maybe more
    assert np.array_equal(sig["t"], np.arange(n) * 0.005)
    assert props["provisional"] is True and props["recording"]["footer"] is True
    streams = load_recording(repaired)
    assert np.array_equal(streams[COMMAND.key].ticks, np.arange(len(streams[COMMAND.key].ticks)))


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("short")
    # Blocks every 20 ms of wall time: the file holds several, so a cut loses the last ticks.
    return launch(_cfg(out, episode__duration=1.0, run__flush_interval=0.02)).recording


def test_a_truncated_file_is_a_clear_error_until_repaired(short_recording, tmp_path):
    data = short_recording.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(RecordingError, match="cut.rrd.*repair"):
        read_episode(cut)
    repair(cut)
    assert verify(cut).ok
    _, sig = read_episode(cut)
    # a prefix of the ticks (all of them when the lost bytes held only later blocks of other
    # entities; the killed-recorder test checks that ticks after the kill are gone)
    assert 0 < len(sig["t"]) <= 201
    assert np.array_equal(sig["t"], np.arange(len(sig["t"])) * 0.005)
    assert (tmp_path / "cut.rrd.orig").read_bytes() == data[: int(len(data) * 0.6)]
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"not a recording at all")
    with pytest.raises(ValueError, match="junk.rrd"):
        repair(junk)
    assert junk.read_bytes() == b"not a recording at all"


def test_the_file_has_scene_blueprint_and_derived_views(short_recording):
    import rerun as rr

    reader = rr.chunk.RrdReader(short_recording)
    assert reader.blueprints(), "the default blueprint travels with the file"
    entities = {c.entity_path for c in reader.stream()}
    for e in (
        L.PLATFORM,
        L.PLATFORM_BOX,
        L.ZMP,
        L.SUPPORT,
        L.COM,
        L.JOINT_RANGE,
        L.PLATFORM_ANGLES,
        L.ACTIVE_ACTIONS,
        f"{L.LINKS}/torso",
        f"{L.LINKS}/L_sole",
        f"{L.SUPPORT_2D}/zone",
        "/__properties/episode",
    ):
        assert f"/{e.lstrip('/')}" in entities, e
    assert any(e.startswith("/world/gorobot2/visual_geometries/") for e in entities)


def test_link_poses_match_pinocchio():
    import pinocchio as pin

    view = RobotView()
    rng = np.random.default_rng(0)
    n = 5
    pos, joints = rng.normal(size=(n, 3)), rng.uniform(-0.5, 0.5, (n, 12))
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    poses = view.link_poses(pos, quat, joints)
    kin = view.kin
    for i in range(n):
        pin.framesForwardKinematics(
            kin.model, kin.data, kin.configuration(pos[i], quat[i], joints[i])
        )
        for name in ("torso", "L_thigh", "R_calf", "L_sole", "R_sole"):
            ref = kin.data.oMf[kin.model.getFrameId(name)]
            p, q = poses[name]
            np.testing.assert_allclose(p[i], ref.translation, atol=1e-12)
            rot = np.column_stack([qrot(q[i], e) for e in np.eye(3)])
            np.testing.assert_allclose(rot, ref.rotation, atol=1e-12)


@pytest.mark.long
def test_live_view_streams_the_same_layout(tmp_path):
    """--connect: a headless rerun receiver gets the same entities and values as the file."""
    from gss.transport.zenoh_bus import free_ports

    port = free_ports(1)[0]
    live = tmp_path / "live.rrd"
    srv = subprocess.Popen(
        [*viewer.rerun_command(), "--port", str(port), "--bind", "127.0.0.1", "--save", str(live)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        url = viewer.grpc_url(port)
        assert viewer.wait_reachable(url)
        result = launch(_cfg(tmp_path / "run", episode__duration=0.5), viewer_url=url)
        b = read_raw(result.recording)
        # the receiver writes as it receives: wait until the file holds the whole stream
        deadline = time.monotonic() + 30.0
        while True:
            try:
                a = read_raw(live)
                if sorted(a.scalars) == sorted(b.scalars) and all(
                    a.scalars[k][1].tobytes() == v.tobytes() for k, (_, v) in b.scalars.items()
                ):
                    break
            except Exception:  # not written yet, or a block half-written
                pass
            assert time.monotonic() < deadline, "the live receiver never got the whole stream"
            time.sleep(0.2)
    finally:
        srv.send_signal(signal.SIGINT)
        try:
            srv.wait(timeout=10)
        except subprocess.TimeoutExpired:  # it is ours: never leave it behind
            srv.kill()
            srv.wait(timeout=10)
    assert os.environ.get(L.VIEWER_ENV) is None  # restored after the launch


def test_an_unreachable_viewer_leaves_the_file_intact(tmp_path, caplog):
    from gss.transport.zenoh_bus import free_ports

    url = viewer.grpc_url(free_ports(1)[0])
    w = RrdWriter(tmp_path / "a.rrd", "a", viewer_url=url, scene=False)
    w.messages(COMMAND.key, np.arange(3), np.arange(3) * 0.005, np.zeros((3, COMMAND.size)))
    w.close()
    assert "no rerun viewer" in caplog.text
    assert load_recording(tmp_path / "a.rrd")[COMMAND.key].ticks.tolist() == [0, 1, 2]


def test_launch_view_and_gss_view_command_lines(monkeypatch, short_recording, capsys, tmp_path):
    from gss.cli import build_parser
    from gss.commands import launch_cmd

    spawned = []

    class Proc:
        pid = 4242

    monkeypatch.setattr(viewer, "spawn", lambda argv, popen=None: spawned.append(argv) or Proc())
    monkeypatch.setattr(viewer, "wait_reachable", lambda url, timeout=10.0: True)
    args = build_parser().parse_args(["launch", "--view", "--viewer-port", "9911"])
    assert launch_cmd.viewer_url(args) == "rerun+http://127.0.0.1:9911/proxy"
    argv = spawned[0]
    assert argv[0].endswith("rerun") and argv[1:5] == ["--port", "9911", "--bind", "127.0.0.1"]
    args = build_parser().parse_args(["launch", "--connect", "9000"])
    assert launch_cmd.viewer_url(args) == "rerun+http://127.0.0.1:9000/proxy"
    assert main(["view", str(short_recording), "--dry-run"]) == 0
    line = capsys.readouterr().out.split()
    assert line[0].endswith("rerun") and line[1:] == [str(short_recording)]  # its own blueprint
    bare = tmp_path / "bare.rrd"
    w = RrdWriter(bare, "bare", scene=False)
    w.close()
    import rerun as rr

    stream = rr.chunk.RrdReader(bare).stream()  # rewrite it without the blueprint store
    stream.write_rrd(tmp_path / "nobp.rrd", application_id=L.APP_ID, recording_id="x")
    assert main(["view", str(tmp_path / "nobp.rrd"), "--dry-run"]) == 0
    rbl = capsys.readouterr().out.split()[-1]
    assert rbl.endswith(".rbl") and verify(rbl).ok  # the default layout beside it
    assert main(["view", str(tmp_path / "missing.rrd")]) == 2
    assert spawned == [argv]  # --dry-run never started anything
