"""`gss platform`: npz output, preset listing, argument errors, console script."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gss.commands import platform_cmd
from platform_sim import PRESETS, ImpactConfig, generate_motion


def run_cli(argv: list[str]) -> int:
    """Run `gss` in-process and return its exit code, however main reports it."""
    from gss.cli import main

    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    return 0 if rc is None else int(rc)


def test_list_prints_preset_names(capsys):
    assert run_cli(["platform", "--list"]) == 0
    assert capsys.readouterr().out.split() == list(PRESETS)


def test_writes_npz_matching_the_library(tmp_path, capsys):
    out = tmp_path / "run" / "motion.npz"
    argv = [
        "platform",
        "--preset",
        "table9-row2",
        "--seed",
        "5",
        "--duration",
        "4",
        "--out",
        str(out),
    ]
    assert run_cli(argv) == 0
    text = capsys.readouterr().out
    assert "samples: 4001" in text and "impacts: 0" in text and "limit   14.00" in text
    ref = generate_motion("table9-row2", np.random.default_rng(5), 4.0)
    with np.load(out) as data:
        for key in ("t", "pose", "vel", "acc", "impact", "push"):
            np.testing.assert_array_equal(data[key], getattr(ref, key))
        assert data["pose"].shape == (4001, 6) and data["push"].shape == (4001, 3)
        assert str(data["preset"]) == "table9-row2"


@pytest.mark.parametrize("kind", ["platform", "push"])
def test_impact_option(tmp_path, capsys, kind):
    out = tmp_path / "imp.npz"
    argv = [
        "platform",
        "--preset",
        "sim-tilt",
        "--seed",
        "1",
        "--duration",
        "12",
        "--out",
        str(out),
        "--impact",
        kind,
        "--dt",
        "0.002",
    ]
    assert run_cli(argv) == 0
    ref = generate_motion("sim-tilt", np.random.default_rng(1), 12.0, 0.002, ImpactConfig(kind))
    with np.load(out) as data:
        np.testing.assert_array_equal(data["impact"], ref.impact)
        np.testing.assert_array_equal(data["pose"], ref.pose)
        assert data["impact"].any()
    assert f"impacts: {ref.impact_times.size}" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--preset", "nope", "--duration", "1"], "valid presets"),
        (["--preset", "sim-tilt", "--duration", "-1"], "duration"),
        (["--preset", "sim-tilt", "--duration", "1", "--dt", "0"], "dt"),
        (["--duration", "1"], "--preset"),
    ],
)
def test_bad_arguments_exit_2(tmp_path, capsys, extra, message):
    out = tmp_path / "x.npz"
    assert run_cli(["platform", *extra, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_argparse_errors_exit_2(capsys):
    assert run_cli(["platform", "--preset", "sim-tilt", "--impact", "kick"]) == 2


def test_command_module_on_its_own_parser(tmp_path, capsys):
    """The subcommand works on any parser, independent of the rest of the CLI."""
    parser = argparse.ArgumentParser(prog="gss")
    platform_cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        ["platform", "--preset", "static", "--duration", "1", "--out", str(tmp_path / "s.npz")]
    )
    assert args.func(args) == 0
    with np.load(tmp_path / "s.npz") as data:
        assert not data["pose"].any()


def _gss_command() -> list[str]:
    exe = shutil.which("gss") or shutil.which("gss", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "gss.cli"]


def test_console_script(tmp_path):
    out = tmp_path / "cli.npz"
    cmd = [
        *_gss_command(),
        "platform",
        "--preset",
        "platform-2dof",
        "--seed",
        "2",
        "--duration",
        "3",
        "--out",
        str(out),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "samples: 3001" in proc.stdout
    with np.load(out) as data:
        assert data["pose"].shape == (3001, 6)
    listing = subprocess.run(
        [*_gss_command(), "platform", "--list"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert listing.returncode == 0 and listing.stdout.split() == list(PRESETS)
    bad = subprocess.run(
        [*_gss_command(), "platform", "--preset", "nope", "--duration", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert bad.returncode == 2 and "valid presets" in bad.stderr
