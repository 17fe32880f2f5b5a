"""`gss launch --plant serial:PORT` against `gss emulate` on pseudo-terminals (real processes)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

GSS = [sys.executable, "-m", "gss.cli"]


def _start_emulator(seed: int) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [*GSS, "emulate", "--seed", str(seed), "--watchdog-ms", "1000", "--platform"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"--plant '(serial:[^']+)'", line)
        if m:
            return proc, m.group(1)
    proc.kill()
    raise AssertionError("emulator did not print its port:\n" + "".join(lines))


def _launch(out: Path, *extra: str) -> dict:
    args = [
        *GSS,
        "launch",
        "--controller",
        "fixed",
        "--preset",
        "table9-row3",
        "--seed",
        "1",
        "--duration",
        "5",
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rec = next(out.glob("episode_*.rrd"))
    assert f"recording {rec}" in proc.stdout
    return json.loads(rec.with_suffix(".json").read_text())


@pytest.fixture
def emulator():
    procs = []

    def start(seed: int) -> str:
        proc, spec = _start_emulator(seed)
        procs.append(proc)
        return spec

    yield start
    for proc in procs:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
        proc.stdout.close()
        assert proc.poll() is not None


@pytest.mark.long
def test_serial_episode_ends_with_the_pybullet_verdict(tmp_path, emulator):
    """Seed 1 on Table 9 row 3 tips the stiff robot: the same verdict over both plants."""
    spec = emulator(seed=1)
    over_serial = _launch(tmp_path / "serial", "--plant", spec)
    in_sim = _launch(tmp_path / "pybullet", "--bus", "inprocess")
    assert in_sim["success"] is False  # a real fall, so the comparison means something
    assert over_serial["success"] == in_sim["success"]
    assert over_serial["failure_time"] == pytest.approx(in_sim["failure_time"], abs=0.05)


def test_unplugged_port_ends_the_run_with_a_clear_message(tmp_path):
    args = [
        *GSS,
        "launch",
        "--plant",
        "serial:/dev/does-not-exist",
        "--duration",
        "1",
        "--no-progress",
        "--out",
        str(tmp_path / "gone"),
    ]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "/dev/does-not-exist" in proc.stdout + proc.stderr


def test_a_lost_serial_link_is_the_cause_the_result_names(tmp_path):
    """The device goes away mid-run: the plant names the port, and so does the result line
    (not the stabilizer or platform that left after the plant stopped)."""
    emu, spec = _start_emulator(seed=0)
    out = tmp_path / "lost"
    args = [*GSS, "launch", "--plant", spec, "--duration", "60", "--no-progress", "--out", str(out)]
    launcher = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        summary = out / "episode_000000.json"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and launcher.poll() is None:
            try:
                if json.loads(summary.read_text())["ticks"] > 0:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.1)
        os.kill(emu.pid, signal.SIGKILL)  # the device is unplugged
        t0 = time.monotonic()
        stdout, stderr = launcher.communicate(timeout=60)
        print(f"launcher ended {time.monotonic() - t0:.2f} s after the device went away")
    finally:
        for proc in (launcher, emu):
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        emu.stdout.close()
    assert launcher.returncode == 1, stdout + stderr
    result = next(line for line in stdout.splitlines() if line.startswith("result"))
    assert "ABORTED" in result and "serial link to /dev/" in result and "lost" in result, result
    assert "stabilizer lost" not in result and "platform lost" not in result
    assert "Traceback" not in stderr
    recorded = json.loads(summary.read_text())["aborted"]  # the file blames no bystander
    assert "plant stopped the episode" in recorded, recorded
