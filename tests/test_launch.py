"""Run configuration, the `gss launch` / `gss node` command lines and process supervision."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

from gss.cli import build_parser, main
from gss.cosim.launch import Supervisor, describe_exit, node_argv
from gss.run_config import RunConfig, config_from_dict, load_config

ROOT = Path(__file__).resolve().parents[1]


def test_default_toml_is_the_dataclass_defaults():
    assert load_config(ROOT / "configs" / "default.toml") == RunConfig()
    assert load_config(None) == RunConfig()


def test_default_toml_lists_every_launch_setting():
    import tomllib

    text = (ROOT / "configs" / "default.toml").read_text()
    listed = tomllib.loads(text)
    for section, values in RunConfig().as_dict().items():
        assert set(listed.get(section, {})) == set(values), section
    assert "come later" not in text  # every motion is implemented


def test_toml_round_trip(tmp_path):
    cfg = RunConfig().with_values(
        episode__seed=12,
        episode__impact="push",
        episode__preset="sim-tilt",
        run__mode="realtime",
        run__out='odd "dir"\\x',
        zenoh__hub_port=7447,
    )
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    assert load_config(path) == cfg


def test_partial_file_keeps_the_other_defaults(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[episode]\nseed = 3\nduration = 2\n")
    cfg = load_config(path)
    assert cfg.episode.seed == 3 and cfg.episode.duration == 2
    assert cfg.run == RunConfig().run and cfg.episode.preset == "table9-row1"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[episode]\nsede = 3\n", "episode.sede"),
        ("[episod]\nseed = 3\n", "[episod]"),
        ("[episode]\nseed = 'three'\n", "episode.seed"),
        ("[episode]\nduration = -1.0\n", "episode.duration"),
        ("[episode]\nsensor_noise = 1\n", "episode.sensor_noise"),
        ("[episode]\ncontroller = 'pid'\n", "episode.controller"),
        ("[episode]\npreset = 'nowhere'\n", "episode.preset"),
        ("[episode]\nmotion = 'hopping'\n", "unknown value 'hopping'"),
        ("[episode]\ncontroller = 'FB2'\n", "does not apply to the double motion"),
        ("[episode]\nimpact = 'earthquake'\n", "episode.impact"),
        ("[run]\nmode = 'fast'\n", "run.mode"),
        ("[run]\nstep_timeout = 0\n", "run.step_timeout"),
        ("[run]\nwatchdog = -0.01\n", "run.watchdog"),
        ("[episode]\ncommand_delay = 2\n", "episode.command_delay"),
        ("[episode]\ncommand_delay = 1.0\n", "episode.command_delay"),
        ("[zenoh]\nhub_port = 70000\n", "zenoh.hub_port"),
        ("episode = 3\n", "episode"),
        ("[episode\nseed = 3\n", "not valid TOML"),
    ],
)
def test_bad_config_file_is_a_clear_error_with_exit_code_2(tmp_path, capsys, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match="bad.toml"):
        load_config(path)
    assert main(["launch", "--config", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "gss launch: error:" in err and needle in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--controller", "nope"], "unknown controller 'nope'"),
        (["--preset", "nowhere"], "unknown platform preset 'nowhere'"),
        (["--motion", "hopping"], "unknown value 'hopping'"),
        (["--motion", "hopping"], "episode.motion"),
        (["--duration", "0"], "episode.duration"),
        (["--config", "/nonexistent/run.toml"], "No such file"),
    ],
)
def test_bad_options_are_clear_errors_with_exit_code_2(capsys, tmp_path, args, needle):
    code = main(["launch", "--bus", "inprocess", "--out", str(tmp_path), "--no-progress", *args])
    assert code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing ran


def test_argparse_choices_exit_2(capsys):
    for argv in (["launch", "--mode", "turbo"], ["launch", "--bus", "mqtt"], ["node", "oracle"]):
        with pytest.raises(SystemExit) as info:
            build_parser().parse_args(argv)
        assert info.value.code == 2


def test_overrides_and_unknown_override():
    cfg = RunConfig().with_values(episode__seed=4, run__bus=None)
    assert cfg.episode.seed == 4 and cfg.run.bus == "zenoh"
    with pytest.raises(ValueError, match="episode.colour"):
        RunConfig().with_values(episode__colour="red")
    with pytest.raises(ValueError, match="unknown section"):
        config_from_dict({"plant": {}})


def test_node_command_line_names_the_node():
    argv = node_argv(
        "stabilizer", Path("/r/config.toml"), ["tcp/127.0.0.1:1"], ["tcp/127.0.0.1:2"], 42
    )
    line = " ".join(argv)
    assert "gss node stabilizer" in line or "gss.cli node stabilizer" in line
    assert "--listen tcp/127.0.0.1:1" in line and "--connect tcp/127.0.0.1:2" in line
    assert "--parent-pid 42" in line and "--launcher-token launcher" in line
    args = build_parser().parse_args(argv[argv.index("node") :])
    assert args.name == "stabilizer" and args.parent_pid == 42


def test_supervisor_kills_a_child_that_ignores_sigterm(tmp_path):
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    sup = Supervisor(tmp_path / "logs")
    proc = sup.spawn("plant", [sys.executable, "-c", stubborn])
    time.sleep(0.3)  # let it install the handler
    t0 = time.monotonic()
    sup.stop_all(0.1)
    assert time.monotonic() - t0 < 1.0
    assert proc.returncode == -signal.SIGKILL and sup.exited["plant"] == -signal.SIGKILL
    assert describe_exit(proc.returncode) == "killed by SIGKILL"
    assert describe_exit(3) == "exit code 3"
    assert sup.running() == []


def test_supervisor_gives_the_recorder_time_to_close_its_files(tmp_path):
    """After SIGTERM the other nodes are killed at once; the recorder may finish writing."""
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    done = tmp_path / "closed"
    slow = (
        "import signal, sys, time\n"
        "def stop(*_):\n"
        "    time.sleep(1.0)\n"
        f"    open({str(done)!r}, 'w').write('ok')\n"
        "    sys.exit(0)\n"
        "signal.signal(signal.SIGTERM, stop)\n"
        "time.sleep(60)\n"
    )
    sup = Supervisor(tmp_path / "logs")
    plant = sup.spawn("plant", [sys.executable, "-c", stubborn])
    recorder = sup.spawn("recorder", [sys.executable, "-c", slow])
    time.sleep(0.5)  # let both install their handlers
    sup.stop_all(0.1)
    assert plant.returncode == -signal.SIGKILL
    assert recorder.returncode == 0 and done.read_text() == "ok"


def test_the_result_blames_the_nodes_own_account_of_the_end(tmp_path):
    """The plant's reason (a lost serial link) or the dead node, never a downstream loss."""
    from gss.cosim.launch import real_cause
    from gss.nodes import EXIT_ABORTED, EXIT_OK, EXIT_STOPPED, reason_file

    sup = Supervisor(tmp_path / "logs")
    sup.log_dir.mkdir()
    sup.exited = {"recorder": EXIT_OK, "stabilizer": EXIT_OK, "plant": EXIT_ABORTED}
    reason_file(tmp_path, "plant").write_text("serial link to /dev/pts/1 lost\n")
    assert real_cause(sup, None) == "serial link to /dev/pts/1 lost"
    sup.exited["recorder"] = -signal.SIGKILL
    assert real_cause(sup, "recorder") == "recorder died (killed by SIGKILL)"
    sup.exited["platform"] = EXIT_STOPPED
    reason_file(tmp_path, "platform").write_text("SIGTERM")
    assert real_cause(sup, "platform") == "platform was stopped: SIGTERM"
    sup.exited["plant"] = EXIT_OK
    assert real_cause(sup, None) is None


def test_a_plant_that_goes_silent_mid_run_counts_as_stalled():
    """The launcher's guard for a plant whose token lives on while its loop is stuck."""
    from gss.cosim.launch import _Watch
    from gss.nodes import FINAL_KEY, PLANT_STATUS_KEY
    from gss.schema import STATUS
    from gss.transport.inprocess import InProcessBus

    bus = InProcessBus()
    watch = _Watch(bus, None, 100)
    try:
        assert not watch.stalled(0.0)  # not started: nothing to miss
        bus.publish_msg(STATUS, 0, 0.0, STATUS.zeros(), key=PLANT_STATUS_KEY)
        assert not watch.stalled(0.0)  # tick 0 is the start-up: not running yet
        bus.publish_msg(STATUS, 20, 0.1, STATUS.zeros(), key=PLANT_STATUS_KEY)
        assert not watch.stalled(5.0)
        time.sleep(0.05)
        assert watch.stalled(0.01) and watch.tick == 20
        bus.publish_msg(STATUS, 40, 0.2, STATUS.zeros(), key=PLANT_STATUS_KEY)
        assert not watch.stalled(5.0)
        bus.publish_msg(STATUS, 100, 0.5, STATUS.zeros(), key=FINAL_KEY)
        assert not watch.stalled(0.0)  # the episode is over
    finally:
        watch.close()
        bus.close()
