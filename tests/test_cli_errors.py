"""What a new user's mistakes get from the `gss` command: one clear line, a non-zero exit, no
traceback, nothing started and every input file left as it was.

Each case runs the real command line in a subprocess (the way a user meets it); a few checks
that need no process (timings, the report printer) call the code directly.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gss.cli import main

GSS = [sys.executable, "-m", "gss.cli"]
PYBULLET_CHATTER = ("pybullet build time", "argv[0]=")


def gss(
    *args: str, cwd: Path, env: dict | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """Run ``gss ARGS`` in ``cwd`` and return the finished process (text output)."""
    return subprocess.run(
        [*GSS, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env
    )


def digest(*paths: Path) -> dict[Path, str]:
    """SHA-256 of each file, to show that a failed command changed none of its inputs."""
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


def one_error_line(proc: subprocess.CompletedProcess, command: str, *needles: str) -> str:
    """The single stderr line of a failed command; it must name every needle."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert line.startswith(f"gss {command}: error: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    for chatter in PYBULLET_CHATTER:
        assert chatter not in proc.stdout + proc.stderr
    return line


@pytest.fixture
def earlier(tmp_path: Path) -> Path:
    """A run folder that already holds seed 0's recording (here: bytes of an earlier run)."""
    out = tmp_path / "D"
    out.mkdir()
    (out / "episode_000000.rrd").write_bytes(b"an earlier run of another controller")
    return out


# -- recordings are never replaced silently -----------------------------------------------------
def test_run_refuses_to_replace_a_recording_and_overwrite_replaces_it(tmp_path, earlier):
    rec = earlier / "episode_000000.rrd"
    before = digest(rec)
    proc = gss("run", "--out", str(earlier), "--duration", "0.05", cwd=tmp_path)
    one_error_line(proc, "run", str(rec), "--overwrite")
    assert digest(rec) == before and not (earlier / "episode_000000.json").exists()
    proc = gss("run", "--out", str(earlier), "--duration", "0.05", "--overwrite", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert digest(rec) != before and (earlier / "episode_000000.json").exists()


@pytest.mark.parametrize("bus", ["zenoh", "inprocess"])
def test_launch_refuses_to_replace_a_recording_before_any_node_starts(tmp_path, earlier, bus):
    rec = earlier / "episode_000000.rrd"
    before = digest(rec)
    proc = gss("launch", "--out", str(earlier), "--bus", bus, "--duration", "0.05", cwd=tmp_path)
    one_error_line(proc, "launch", str(rec), "--overwrite")
    assert digest(rec) == before
    assert sorted(p.name for p in earlier.iterdir()) == ["episode_000000.rrd"]  # no logs, config


def test_the_recorder_node_refuses_too(tmp_path, earlier):
    from gss.nodes.recorder_node import RecorderNode
    from gss.run_config import RunConfig
    from gss.transport.inprocess import InProcessBus

    cfg = RunConfig().with_values(run__out=str(earlier))
    with pytest.raises(ValueError, match="--overwrite"):
        RecorderNode(InProcessBus(), cfg)
    node = RecorderNode(InProcessBus(), cfg.with_values(run__overwrite=True))
    node.close()  # never started: closing is still safe


# -- bad arguments fail at once, before anything runs -------------------------------------------
def test_evaluate_rejects_a_missing_model_at_once(tmp_path):
    out = tmp_path / "ev"
    proc = gss(
        "evaluate", "--controller", "gss:/nonexistent.npz", "--episodes", "1", "--out", str(out),
        cwd=tmp_path,
    )  # fmt: skip
    one_error_line(proc, "evaluate", "/nonexistent.npz")
    assert not out.exists()


def test_launch_inprocess_with_a_missing_model_is_one_line(tmp_path):
    out = tmp_path / "run"
    proc = gss("launch", "--bus", "inprocess", "--controller", "gss:missing.npz", "--out",
               str(out), cwd=tmp_path)  # fmt: skip
    one_error_line(proc, "launch", "missing.npz")
    assert not out.exists()


def test_validation_takes_well_under_a_second_once_started(tmp_path, capsys):
    """After the command's imports, a bad model or port fails before any work starts."""
    cases = (
        ["evaluate", "--controller", "gss:/nonexistent.npz", "--out", str(tmp_path / "e")],
        ["launch", "--controller", "gss:/nonexistent.npz", "--out", str(tmp_path / "l")],
        ["launch", "--plant", "serial:/dev/does-not-exist", "--out", str(tmp_path / "s")],
    )
    for args in cases:
        assert main(args) == 2  # the first call pays for the imports
    for args in cases:
        t0 = time.monotonic()
        assert main(args) == 2
        assert time.monotonic() - t0 < 1.0, args
    capsys.readouterr()
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("port", "needle"),
    [("/dev/does-not-exist", "no serial port /dev/does-not-exist"), ("/dev/null", "not a serial")],
)
def test_launch_rejects_a_bad_serial_port_before_any_node_starts(tmp_path, port, needle):
    out = tmp_path / "run"
    proc = gss("launch", "--plant", f"serial:{port}", "--out", str(out), cwd=tmp_path)
    one_error_line(proc, "launch", needle)
    assert not out.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["generate", "--episodes", "1"],
        ["verify", "--episodes", "1"],
        ["evaluate", "--controller", "TC1", "--episodes", "1"],
        ["headroom", "--episodes", "1"],
        ["check-ranking"],
        ["run", "--duration", "0.1"],
    ],
)
def test_an_output_folder_that_is_a_file_is_refused_before_the_work(tmp_path, capsys, argv):
    taken = tmp_path / "taken"
    taken.write_bytes(b"a user's file")
    assert main([*argv, "--out", str(taken)]) == 2  # generate used to run every episode first
    out = capsys.readouterr()
    assert out.err.strip().splitlines() == [
        f"gss {argv[0]}: error: --out {taken} is a file; it names a folder"
    ]
    assert taken.read_bytes() == b"a user's file"


def test_an_output_folder_under_a_file_is_refused_and_nothing_is_made(tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.write_bytes(b"a user's file")
    assert main(["headroom", "--episodes", "1", "--out", str(taken / "a" / "b")]) == 2
    assert f"cannot create --out {taken / 'a' / 'b'}: {taken} is a file" in capsys.readouterr().err
    assert main(["urdf", "--out", str(tmp_path / "new" / "sub" / "x.urdf")]) == 0  # made on write
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new", "taken"]


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["urdf"], "is a folder; it names a file"),
        (["platform", "--preset", "sim-tilt", "--duration", "1"], "is a folder; it names a file"),
        (["train", "nothing-here"], "is a folder; it names a file"),  # before reading any data
        (["workspace"], "is a folder; it names a file"),
    ],
)
def test_an_output_file_that_is_a_folder_is_refused(tmp_path, capsys, argv, needle):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err


def test_a_path_error_no_check_foresaw_is_still_one_line(monkeypatch, capsys):
    def unwritable(params):
        raise IsADirectoryError(21, "Is a directory", "/somewhere")

    monkeypatch.setattr("gss.commands.urdf_cmd.load_params", unwritable)
    assert main(["urdf", "--out", "x.urdf"]) == 2
    err = capsys.readouterr().err
    assert err == "gss urdf: error: Is a directory: /somewhere\n"


def test_a_figure_without_a_file_ending_is_refused(tmp_path, capsys):
    # matplotlib would write workspace.png beside the name it was given
    assert main(["workspace", "--out", str(tmp_path / "workspace")]) == 2
    assert "needs one of the file endings .png, .pdf, .svg" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_folder_as_config_is_a_clear_error(tmp_path):
    proc = gss("launch", "--config", ".", "--out", str(tmp_path / "run"), cwd=tmp_path)
    one_error_line(proc, "launch", ". is a folder")


def test_a_non_utf8_config_names_the_file(tmp_path):
    config = tmp_path / "latin1.toml"
    config.write_bytes("[episode]\nseed = 1  # caf\xe9\n".encode("latin-1"))
    before = digest(config)
    proc = gss("launch", "--config", str(config), "--out", str(tmp_path / "run"), cwd=tmp_path)
    one_error_line(proc, "launch", str(config), "UTF-8")
    assert digest(config) == before


@pytest.mark.parametrize("command", ["run", "launch"])
def test_a_bad_learned_stabilizer_option_names_it(tmp_path, command):
    proc = gss(command, "--controller", "gss?omega=abc", "--out", str(tmp_path / "r"),
               cwd=tmp_path)  # fmt: skip
    one_error_line(proc, command, "omega", "'abc'")
    assert not (tmp_path / "r").exists()


def test_the_generate_command_names_a_bad_pool_in_one_line(tmp_path):
    proc = gss("generate", "--motion", "double", "--switch-pool", "FC,FE",
               "--out", str(tmp_path / "d"), cwd=tmp_path)  # fmt: skip
    one_error_line(proc, "generate", "FC", "double")
    assert not (tmp_path / "d").exists()


def test_train_names_an_unknown_variable_group_before_reading_any_data(tmp_path):
    proc = gss("train", str(tmp_path / "nothing"), "--option-groups", "platform,platfrom",
               "--out", str(tmp_path / "m.npz"), cwd=tmp_path)  # fmt: skip
    one_error_line(proc, "train", "platfrom")
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize(
    "option, needle",
    [
        (["--home", "TX9"], "TX9"),
        (["--floor", "1.5"], "--floor"),
        (["--selection", "options", "--no-options"], "--no-options"),
    ],
)
def test_train_refuses_bad_run_defaults_before_reading_any_data(tmp_path, option, needle):
    proc = gss("train", str(tmp_path / "nothing"), *option, "--out", str(tmp_path / "m.npz"),
               cwd=tmp_path)  # fmt: skip
    one_error_line(proc, "train", needle)
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize("command", ["run", "launch", "evaluate"])
def test_a_negative_seed_names_the_option(tmp_path, command):
    proc = gss(command, "--seed", "-5", "--out", str(tmp_path / "r"), cwd=tmp_path)
    one_error_line(proc, command, "--seed", "-5")


def test_a_random_bytes_model_is_a_clear_error(tmp_path):
    model = tmp_path / "random.npz"
    model.write_bytes(os.urandom(512))
    before = digest(model)
    proc = gss("run", "--controller", f"gss:{model}", "--out", str(tmp_path / "r"), cwd=tmp_path)
    line = one_error_line(proc, "run", str(model), "not an npz archive")
    assert "allow_pickle" not in line and digest(model) == before


# -- what the commands say ----------------------------------------------------------------------
def test_launch_help_lists_every_kind_of_controller(tmp_path):
    proc = gss("launch", "--help", cwd=tmp_path)
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    for name in ("gss (the embedded model)", "gss:MODEL", "switch", "TC1", "fixed"):
        assert name in text, name


def test_view_without_a_display_fails_and_offers_the_alternatives(tmp_path):
    rec = tmp_path / "episode_000000.rrd"
    assert gss("run", "--duration", "0.05", "--out", str(tmp_path), cwd=tmp_path).returncode == 0
    before = digest(rec)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.pop("WAYLAND_SOCKET", None)
    proc = gss("view", str(rec), cwd=tmp_path, env=env)
    one_error_line(proc, "view", "no display", "--web-viewer", "--dry-run")
    assert digest(rec) == before


@pytest.mark.parametrize("kind", ["empty", "evaluate", "headroom"])
def test_report_on_a_folder_that_is_no_verify_run_is_a_clear_error(tmp_path, kind):
    run = tmp_path / "run"
    run.mkdir()
    if kind != "empty":
        (run / "summary.json").write_text('{"cells": [], "oracle": []}')
        (run / "episodes.csv").write_text("controller,seed\n")
    if kind == "headroom":
        (run / "headroom.csv").write_text("seed,tick\n")
    inputs = list(run.iterdir())
    before = digest(*inputs)
    proc = gss("report", str(run), cwd=tmp_path)
    named = {"empty": [], "evaluate": ["gss evaluate"], "headroom": ["gss headroom", "headroom*/"]}
    one_error_line(proc, "report", str(run), "gss verify", *named[kind])
    assert digest(*inputs) == before and sorted(run.iterdir()) == sorted(inputs)  # no report/


def test_a_run_prints_no_pybullet_chatter(tmp_path):
    proc = gss("run", "--duration", "0.05", "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for chatter in PYBULLET_CHATTER:
        assert chatter not in proc.stdout + proc.stderr, chatter


def test_launch_says_what_it_waits_for_and_how_to_view_the_recording(tmp_path):
    out = tmp_path / "run"
    proc = gss("launch", "--duration", "0.05", "--out", str(out), "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rec = out / "episode_000000.rrd"
    assert "gss launch: waiting for recorder, plant, stabilizer, platform to start" in proc.stderr
    assert f"recording {rec}\n" in proc.stdout and f"view      gss view {rec}\n" in proc.stdout
    printed = proc.stdout + proc.stderr
    printed += "".join(log.read_text() for log in (out / "logs").glob("*.log"))
    for chatter in PYBULLET_CHATTER:  # the node processes import and connect pybullet too
        assert chatter not in printed, chatter


def test_the_summary_never_names_a_recording_that_is_not_there(tmp_path, capsys):
    from gss.commands.launch_cmd import print_report
    from gss.cosim.launch import LaunchResult

    missing = tmp_path / "episode_000000.rrd"
    aborted = {"success": None, "aborted": "recorder died (killed by SIGKILL)", "ticks": 0}
    print_report(LaunchResult(missing, aborted, 1, 2.0, 0.0, 0))
    out = capsys.readouterr().out
    assert "recording none (no file was written)" in out and str(missing) not in out
    assert "ABORTED (recorder died (killed by SIGKILL))" in out and "gss view" not in out


def test_the_summary_gives_each_process_cpu_per_tick_and_the_cores(tmp_path, capsys):
    from gss.commands.launch_cmd import cpu_line, print_report
    from gss.cosim.launch import LaunchResult

    cpu = {"plant": 2.5, "stabilizer": 1.75, "recorder": 0.5, "platform": 0.25, "launcher": 0.0625}
    print_report(LaunchResult(tmp_path / "e.rrd", {"success": True}, 0, 2.0, 1.0, 200, cpu_ms=cpu))
    out = capsys.readouterr().out
    cores = len(os.sched_getaffinity(0))
    line = cpu_line(cpu)
    assert f"cpu       {line}\n" in out
    assert line.startswith("ms per tick plant 2.50, stabilizer 1.75, recorder 0.50, platform 0.25")
    assert line.endswith(f"launcher 0.06; 5.06 ms on {cores} core{'s' if cores != 1 else ''}")
    print_report(LaunchResult(tmp_path / "e.rrd", {"success": True}, 0, 2.0, 1.0, 200))
    assert "cpu " not in capsys.readouterr().out  # nothing measured, nothing said


def test_a_nodes_loop_cpu_is_read_back_from_its_exit_line(capsys):
    """The node writes it (gss.commands.node_cmd), the launcher reads it from the node's log."""
    from types import SimpleNamespace

    from gss.commands.node_cmd import _report
    from gss.cosim.launch import _loop_cpu

    node = SimpleNamespace(name="plant", tick=500, run_wall=1.5, exit_code=0, reason="", rejected=0)
    _report(node, 3.1, 1.2345)
    line = capsys.readouterr().err
    assert "loop cpu 1.234 s" in line or "loop cpu 1.235 s" in line
    assert _loop_cpu("an earlier line\n" + line) == pytest.approx(1.2345, abs=1e-3)
    assert _loop_cpu("plant: exit 3 (start-up timed out), rejected 0, 30.0 s wall") is None
