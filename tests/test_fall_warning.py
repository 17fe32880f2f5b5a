"""How early a learned value warns of a fall: the table by hand, and the warning of a value
learned where the fall's approach is known (gss.studies.fall_warning)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_learning_options import _episodes as option_episodes

from gss.catalog import CONTROL_DT, CONTROLLER_NAMES
from gss.data.transitions import Transitions
from gss.estimation.system_variables import VARIABLE_NAMES
from gss.learning.train import TrainConfig, option_values_for
from gss.studies.fall_warning import (
    EpisodeValue,
    PolicySwitch,
    held_out_values,
    policy_switches,
    values_at_switches,
    warning_table,
)

PZ = VARIABLE_NAMES.index("platform.z")


def test_warning_table_counts_alarms_warnings_and_leads_as_by_hand():
    t = np.arange(10.0)
    episodes = [
        EpisodeValue(False, 10.0, t, np.array([0.9] * 4 + [0.15] + [0.9] * 5)),  # dips once
        EpisodeValue(False, 10.0, t, np.full(10, 0.8)),
        EpisodeValue(True, 10.0, t, np.array([0.9] * 8 + [0.25, 0.1])),  # below 0.3 at 8 s
        EpisodeValue(True, 6.0, t[:6], np.array([0.9] * 3 + [0.5, np.inf, 0.18])),
    ]
    low, high = warning_table(episodes, floors=(0.2, 0.3), lead=1.5)
    assert low == {
        "floor": 0.2,
        "stood": 2,
        "false_alarms": 1,
        "alarm_time_share": 1 / 20,
        "fell": 2,
        "warned": 0,  # 0.1 at 9 s (1 s ahead), 0.18 at 5 s (1 s ahead)
        "leads": [1.0, 1.0],
    }
    assert high["false_alarms"] == 1 and high["warned"] == 1 and high["leads"] == [1.0, 2.0]


def _journal(path, results: list[dict]) -> None:
    """A `gss headroom --policy` journal as the runner writes it, with a half-written last line."""
    lines = [json.dumps({"key": f"k{i}", "ok": True, "result": r}) for i, r in enumerate(results)]
    path.write_text("\n".join(lines) + '\n{"key": "cut', encoding="utf-8")


def _point(tick: int, chosen: str) -> dict:
    return {"tick": tick, "base": "TC1", "chosen": chosen}


def test_the_value_at_the_policys_switches_as_by_hand(tmp_path):
    """Switches are read from the journal (not where the policy kept its base); the value is the
    last sample at or before the switch, the window's minimum, and how often standing held-out
    episodes are that low; a seed not held out is left out, and so is a seed's second switch
    (the policy's trajectory is no longer the recorded base's)."""
    journal = tmp_path / "episodes.jsonl"
    _journal(
        journal,
        [
            {"seed": 6, "success": True, "base_success": True, "points": [_point(800, "FB1")]},
            {
                "seed": 5,
                "success": True,
                "base_success": False,
                "points": [
                    _point(200, "TC1"),
                    _point(1300, "TB1"),
                    _point(1500, ""),
                    _point(1700, "FC1"),
                ],
            },  # fmt: skip
            {"seed": 9, "success": False, "base_success": False, "points": [_point(100, "TE1")]},
        ],
    )
    switches = policy_switches(journal)
    assert switches == [
        PolicySwitch(5, 1300 * CONTROL_DT, "TB1", False, True),
        PolicySwitch(5, 1700 * CONTROL_DT, "FC1", False, True),
        PolicySwitch(6, 800 * CONTROL_DT, "FB1", True, True),
        PolicySwitch(9, 100 * CONTROL_DT, "TE1", False, False),
    ]
    t = np.arange(10.0)
    episodes = [
        EpisodeValue(True, 10.0, t, np.array([0.9] * 5 + [0.35, 0.4, 0.3, 0.2, 0.1]), seed=5),
        EpisodeValue(False, 10.0, t, np.array([0.9] * 4 + [0.5] + [0.9] * 5), seed=6),
        EpisodeValue(False, 10.0, t, np.full(10, 0.8), seed=7),
    ]
    fell, stood = values_at_switches(switches, episodes, window=2.0)
    assert fell["switch"].seed == 5 and stood["switch"].seed == 6
    assert fell["value"] == 0.4 and fell["window_min"] == 0.35  # samples at 5 and 6 s
    assert fell["before_fall"] == pytest.approx(3.5)
    assert fell["standing_share"] == 0.0 and fell["standing_episodes"] == 0
    assert stood["value"] == 0.5 and stood["before_fall"] is None
    assert stood["standing_share"] == 1 / 20 and stood["standing_episodes"] == 1


def _episodes(falls: list[bool], n: int, rng: np.random.Generator) -> Transitions:
    """TC1 episodes of n ticks (test_learning_options' builder): a falling one's platform.z
    counts the ticks to its fall (in 0.1 mm), a standing one's stays beyond that range."""
    runs = []
    for fall in falls:
        x = np.zeros((n + 1, len(VARIABLE_NAMES)))
        x[:, PZ] = (n - np.arange(n + 1)) * 1e-4 if fall else rng.uniform(0.025, 0.035, n + 1)
        runs.append(("TC1", x, fall))
    return option_episodes(runs)


def test_a_value_learned_where_the_falls_approach_is_known_warns_when_it_should():
    """The value's drop below a floor comes where the chain's exact return crosses it, within
    the bases' smoothing (0.1 s here); the standing held-out episodes raise no alarm; a state
    the data never saw is no warning (its extrapolated value is no evidence of a fall)."""
    rng = np.random.default_rng(2)
    n = 200
    cfg = TrainConfig(min_rows=20, option_horizon=0.5, option_features=1, option_width=0.1)
    train = _episodes([True, False] * 15, n, rng)
    opts, chosen = option_values_for(train, train.reward, cfg, rng)
    assert opts is not None and chosen == {"TC1": [PZ]}
    test = _episodes([True, False, False], n, rng)
    test.x[test.episode == 2, PZ] = 1.0  # far outside the data: unsupported
    tc1 = CONTROLLER_NAMES.index("TC1")
    episodes = held_out_values(test, opts, tc1, cfg.min_support, stride=1)
    assert [e.fell for e in episodes] == [True, False, False]
    assert np.isinf(episodes[2].value).all()
    gamma = opts.gamma
    left = np.arange(1, n + 1)
    exact = (0.9 * (1 - gamma ** (left - 1)) / (1 - gamma) - 100.0 * gamma ** (left - 1)) * (
        1 - gamma
    )
    for row in warning_table(episodes, floors=(0.2, 0.5), lead=0.0):
        crossing = left[np.flatnonzero(exact >= row["floor"])[0] - 1] * CONTROL_DT
        assert row["false_alarms"] == 0 and row["fell"] == 1
        assert row["leads"][0] == pytest.approx(crossing, abs=0.1), (row, crossing)
    with pytest.raises(ValueError, match="no ticks of TE1"):
        held_out_values(test, opts, CONTROLLER_NAMES.index("TE1"), 0.05, 1)


def test_the_study_runs_on_recordings_split_by_seed(tmp_path, capsys):
    """`python -m gss.studies.fall_warning` on two recorded TC1 episodes: seed 0 trains, seed 1
    is held out; a split that leaves nothing held out is refused in one line."""
    from gss.cli import main as gss
    from gss.studies.fall_warning import main

    out = tmp_path / "tc1"
    assert gss(["generate", "--motion", "double", "--controller", "TC1", "--preset",
                "table9-row1", "--episodes", "2", "--switching", "0", "--duration", "1",
                "--seed", "0", "--workers", "1", "--out", str(out)]) == 0  # fmt: skip
    capsys.readouterr()
    png = tmp_path / "warning.png"
    assert main([str(out), "--split", "1", "--stride", "20", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("TC1's value over ") and "training transitions" in lines[0]
    assert lines[-1] == f"wrote {png}"
    rows = [line.split() for line in lines[2:-1]]
    assert [r[0] for r in rows] == ["0.10", "0.20", "0.30", "0.40", "0.50"]
    assert all(r[1:4] == ["0", "of", "1"] for r in rows)  # the held-out episode stands
    journal = tmp_path / "hr"
    journal.mkdir()
    _journal(journal / "episodes.jsonl", [
        {"seed": 1, "success": True, "base_success": True, "points": [_point(100, "TB1")]},
    ])  # fmt: skip
    assert main([str(out), "--split", "1", "--stride", "20", "--switches", str(journal)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-2] == "the value where the policy left the base (1 switches on held-out seeds):"
    assert lines[-1].startswith("  seed 1   0.50 s -> TB1  (base stands; policy stood): value ")
    assert lines[-1].endswith(" standing episodes")
    with pytest.raises(SystemExit):
        main([str(out), "--split", "1", "--switches", str(tmp_path / "nowhere")])
    assert "no headroom journal there" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(out), "--split", "5"])
    assert "leaves no training or no held-out recordings" in capsys.readouterr().err
