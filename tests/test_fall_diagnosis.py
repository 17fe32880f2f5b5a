"""The fall diagnosis of `gss evaluate`: contact phase of the fall and what saturated before it."""

import numpy as np
import pytest

from gss.studies.fall_diagnosis import count, diagnose, fall_phase, saturations, tip_onset

DT = 0.005
N = 400  # 2 s


def _stance(*segments: tuple[int, int]) -> np.ndarray:
    """Stance codes from (code, ticks) segments."""
    return np.concatenate([np.full(n, code, dtype=np.int8) for code, n in segments])


@pytest.mark.parametrize(
    ("stance", "moving", "phase"),
    [
        (_stance((0, 300), (2, 100)), False, "single support"),  # lifted 0.5 s before the fall
        (_stance((0, 350), (2, 50)), False, "lift-off"),  # 0.25 s before
        (_stance((3, 360), (0, 40)), False, "touchdown"),
        (_stance((0, 100), (2, 300)), False, "single support"),
        (_stance((0, 400)), True, "weight shift"),
        (_stance((0, 400)), False, "double support"),
    ],
)
def test_fall_phase(stance, moving, phase):
    theta_d = np.zeros((N, 12))
    if moving:
        theta_d[:, 3] = np.linspace(0.0, 0.1, N)
    assert fall_phase(stance, theta_d, N - 1, DT) == phase


def _signals(**over) -> tuple[dict, dict]:
    sig = {
        "t": np.arange(N) * DT,
        "joint_pos": np.zeros((N, 12)),
        "command_vel": np.zeros((N, 12)),
        "support_margin": np.full(N, 0.03),
        "stance": np.zeros(N, dtype=np.int8),
        "theta_d": np.zeros((N, 12)),
        "flip": np.zeros((N, 2)),
    }
    diag = {
        "joint_torque": np.zeros((N, 12)),
        "rejected": np.zeros(N, dtype=bool),
        "sole_platform": np.zeros((N, 2, 3)),
    }
    for k, v in over.items():
        (sig if k in sig else diag)[k] = v
    return sig, diag


LIMITS = (np.full(12, -1.0), np.full(12, 1.0), np.full(12, 3.0), np.full(12, 80.0))


def _found(**over) -> list[str]:
    sig, diag = _signals(**over)
    return saturations(sig, diag, *LIMITS, N - 1, DT)


def test_nothing_saturated_in_a_calm_episode():
    assert _found() == []


def test_each_saturation_is_found():
    pos = np.zeros((N, 12))
    pos[-10, 4] = 0.995
    assert _found(joint_pos=pos) == ["joint position"]
    vel = np.zeros((N, 12))
    vel[-5, 0] = -3.0
    assert _found(command_vel=vel) == ["joint velocity"]
    tau = np.zeros((N, 12))
    tau[-20, 3] = 80.0
    assert _found(joint_torque=tau) == ["torque"]
    rej = np.zeros(N, dtype=bool)
    rej[-1] = True
    assert _found(rejected=rej) == ["conditioning"]
    margin = np.full(N, 0.03)
    margin[-3] = 0.001
    assert _found(support_margin=margin) == ["zmp edge"]
    soles = np.zeros((N, 2, 3))
    soles[:, 1, 0] = np.linspace(0, 0.02, N)  # the right sole creeps 2 cm in 2 s: 5 mm in 0.5 s
    assert _found(sole_platform=soles) == []
    soles[-50:, 1, 0] = 0.02 + np.linspace(0, 0.015, 50)
    assert _found(sole_platform=soles) == ["slip"]


def test_saturation_before_the_window_is_not_counted():
    tau = np.zeros((N, 12))
    tau[10, 3] = 80.0  # 1.95 s before the fall
    assert _found(joint_torque=tau) == []


def test_the_window_ends_where_the_support_began_to_tip():
    flip = np.zeros((N, 2))
    flip[300:, 0] = np.linspace(0.05, 0.8, 100)  # tipping over the last 0.5 s
    assert tip_onset(flip, N - 1) == 299
    tau = np.zeros((N, 12))
    tau[350:, 3] = 80.0  # saturated only while tipping
    assert _found(joint_torque=tau, flip=flip) == []
    tau[250, 3] = 80.0  # and once before it began
    assert _found(joint_torque=tau, flip=flip) == ["torque"]


def test_diagnose_and_count():
    sig, diag = _signals()
    assert diagnose(sig, diag, LIMITS, False, DT) == {"fall_phase": "", "saturated": ""}
    rej = np.zeros(N, dtype=bool)
    rej[-1] = True
    margin = np.full(N, 0.03)
    margin[-1] = -0.01
    sig, diag = _signals(rejected=rej, support_margin=margin)
    d = diagnose(sig, diag, LIMITS, True, DT)
    assert d == {"fall_phase": "double support", "saturated": "conditioning;zmp edge"}
    rows = [d, {"fall_phase": "lift-off", "saturated": "zmp edge"}, {"fall_phase": ""}]
    assert count(rows) == {
        "fall_phases": {"lift-off": 1, "double support": 1},
        "saturations": {"conditioning": 1, "zmp edge": 2},
    }
