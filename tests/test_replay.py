"""`gss replay`: recorded inputs to a stabilizer reproduce a deterministic controller's commands."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from gss.cli import main
from gss.cosim.launch import launch
from gss.cosim.replay import replay
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.run_config import RunConfig

GSS = Path(sys.executable).with_name("gss")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A co-simulation recording of the (deterministic) TB2 controller, with platform pushes."""
    out = tmp_path_factory.mktemp("tb2")
    cfg = RunConfig().with_values(
        run__bus="inprocess",
        run__out=str(out),
        episode__seed=4,
        episode__duration=1.5,
        episode__controller="TB2",
        episode__motion="stepping",
        episode__impact="push",
    )
    result = launch(cfg)
    assert result.summary["ticks"] == 300
    return result.recording


def test_replay_reproduces_the_recorded_commands(recorded):
    r = replay(recorded)
    assert r.identical and r.compared == 301 and r.missing == 0 and r.controller == "TB2"
    assert r.max_diff["robot/command/joint_pos"] == 0.0
    assert r.max_diff["gss/stabilizer/x"] == 0.0  # the stabilizer's records too


def test_replay_over_zenoh_reproduces_them_too(recorded):
    r = replay(recorded, bus="zenoh")
    assert r.identical and r.compared == 301


def test_another_controller_differs_and_the_cli_says_so(recorded, capsys):
    r = replay(recorded, controller="fixed")
    assert not r.identical and r.max_abs > 1e-3 and r.first_diff_tick is not None
    assert main(["replay", str(recorded), "--tolerance", "0"]) == 0
    out = capsys.readouterr().out
    assert "IDENTICAL" in out and "compared  301 commands, 0 missing" in out
    assert main(["replay", str(recorded), "--controller", "fixed", "--tolerance", "0"]) == 1
    assert "first     difference at tick" in capsys.readouterr().out


def test_a_run_episode_recording_replays_too(tmp_path):
    res = run_episode(EpisodeSpec(seed=2, duration=1.0, controller="TB2"))
    r = replay(res.save(tmp_path))  # its platform acceleration is rebuilt from the seed
    assert r.identical and r.compared == len(res.signals["t"]) - 1


def test_realtime_replay_keeps_the_recorded_pace(recorded):
    t0 = time.monotonic()
    r = replay(recorded, realtime=True)
    assert time.monotonic() - t0 >= 1.45 and r.identical


def test_an_external_stabilizer_process_runs_against_the_recording(recorded, tmp_path):
    procs = []

    def start(endpoint: str, cfg: RunConfig) -> None:
        config = tmp_path / "config.toml"
        config.write_text(cfg.to_toml())
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    str(GSS),
                    "node",
                    "stabilizer",
                    "--config",
                    str(config),
                    "--connect",
                    endpoint,
                ],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )

    try:
        r = replay(recorded, bus="zenoh", external=True, on_endpoint=start)
        assert r.identical and r.compared == 301
        assert procs[0].wait(timeout=10) == 0  # it left when the replay ended
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_replay_view_dry_run_prints_the_viewer_command(recorded, capsys):
    assert main(["replay", str(recorded), "--view", "--dry-run"]) == 0
    first = capsys.readouterr().out.splitlines()[0].split()
    assert first[0].endswith("rerun") and first[1] == str(recorded)
