"""The main job end to end: `gss run`, `gss urdf`, and episode determinism."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from gss.cli import main
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.recording import read_episode


def test_same_seed_same_episode_other_seed_differs():
    a = run_episode(EpisodeSpec("table9-row2", seed=4, duration=1.0))
    b = run_episode(EpisodeSpec("table9-row2", seed=4, duration=1.0))
    c = run_episode(EpisodeSpec("table9-row2", seed=5, duration=1.0))
    for key in ("joint_pos", "gyro", "ft", "platform_pose", "com"):
        np.testing.assert_array_equal(a.signals[key], b.signals[key])
    assert not np.array_equal(a.signals["platform_pose"], c.signals["platform_pose"])
    assert not np.array_equal(a.signals["gyro"], c.signals["gyro"])


def test_gss_run_writes_result_and_prints_summary(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "gss.cli",
            "run",
            "--seed",
            "2",
            "--duration",
            "1.0",
            "--preset",
            "table9-row1",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "result   stood" in proc.stdout
    summary = json.loads((out / "episode_000002.json").read_text())
    assert summary["success"] is True and summary["ticks"] == 200
    _, data = read_episode(out / "episode_000002.rrd")
    assert data["joint_pos"].shape == (201, 12)
    assert data["ft"].shape == (201, 2, 6)
    # Both feet carry the robot's weight between them.
    assert data["ft"][-1, :, 2].sum() == pytest.approx(294.3, rel=0.05)


def test_gss_run_rejects_bad_input(capsys):
    assert main(["run", "--preset", "nope"]) == 2
    assert "unknown platform preset" in capsys.readouterr().err
    assert main(["run", "--duration", "-1"]) == 2


def test_gss_urdf_writes_a_loadable_urdf(tmp_path):
    out = tmp_path / "robot.urdf"
    assert main(["urdf", "--out", str(out)]) == 0
    model = pin.buildModelFromUrdf(str(out), pin.JointModelFreeFlyer())
    assert model.nq == 19 and model.nv == 18
    client = pb.connect(pb.DIRECT)
    try:
        rid = pb.loadURDF(str(out), physicsClientId=client)
        assert pb.getNumJoints(rid, physicsClientId=client) == 14  # 12 joints + 2 sole frames
    finally:
        pb.disconnect(client)
