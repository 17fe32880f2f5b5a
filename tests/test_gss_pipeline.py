"""The learned stabilizer end to end: generate → transitions → train → model file → run time."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from gss.cli import main
from gss.control.actions import JOINT, SWING
from gss.control.switching import SwitchingController
from gss.control.targets import motion_targets
from gss.data.recordings import recording_files
from gss.data.sources import load_transitions
from gss.data.transitions import build_transitions, episode_rows
from gss.episode.factory import make_controller
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel, default_model_path
from gss.learning.stabilizer import GlobalStabilizer
from gss.learning.train import TrainConfig, table7, train
from gss.studies.generate import generate, plan

SMALL = TrainConfig(min_rows=20, value_features=3, map_features=2, width=1.0, threshold=0.1)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """Six short episodes: three controllers and three random-switching runs."""
    out = tmp_path_factory.mktemp("train")
    jobs = plan(out, ["double"], [None], "table9-row2", 1, 3, 0, 2.0, ["TC2", "TB2", "TE1"])
    assert len(jobs) == 6
    summaries = list(generate(jobs, workers=2))
    assert len(summaries) == 6
    return out


@pytest.fixture(scope="module")
def model(data_dir):
    return train(load_transitions([data_dir]), SMALL)


def test_transitions_pair_ticks_within_episodes():
    sig = {
        "x": np.arange(5 * 113, dtype=float).reshape(5, 113),
        "active": np.ones((5, 35)),
        "level": np.full((5, 35), 2),
        "ddtheta": np.zeros((5, 12)),
        "q": np.zeros((5, 35)),
        "stance": np.zeros(5),
        "reward": np.array([1, 0.9, 0.8, 0.7, -100]),
        "failed": np.array([0, 0, 0, 0, 1], dtype=bool),
    }
    rows = episode_rows(sig)
    assert len(rows["reward"]) == 4  # 4 pairs, the last one into the failure
    np.testing.assert_array_equal(rows["reward"], [0.9, 0.8, 0.7, -100])
    assert rows["terminal"].tolist() == [False] * 3 + [True]
    np.testing.assert_array_equal(rows["x_next"][0], sig["x"][1])
    ok = dict(sig, failed=np.zeros(5, dtype=bool), reward=np.ones(5))
    tr = build_transitions([ok, ok])
    assert len(tr) == 8 and tr.n_episodes == 2  # no transition spans two episodes
    assert not np.any((tr.episode[:-1] != tr.episode[1:]) & (tr.tick[1:] != 0))


def test_switching_controller_is_seeded_and_switches():
    targets = motion_targets("double", duration=6.0)

    def run(seed):
        c = SwitchingController("double", motion=targets, mean_hold=0.5, min_hold=0.1)
        c.reset(np.random.default_rng(seed))
        for _ in range(1000):
            c.command(np.zeros(6), np.zeros(6), np.zeros(6))
        return c.history

    a, b, other = run(3), run(3), run(4)
    assert a == b and a != other
    assert len({name for _, name in a}) >= 3
    assert all(name[:2] in ("TC", "TE", "TB") for _, name in a)  # double: torso families only


def test_generate_is_resumable_and_names_files(data_dir):
    files = recording_files([data_dir])
    assert len(files) == 6
    assert any("/switch/" in str(f) for f in files)
    jobs = plan(data_dir, ["double"], [None], "table9-row2", 1, 3, 0, 2.0, ["TC2", "TB2", "TE1"])
    assert list(generate(jobs, workers=1)) == []  # everything is already there


def test_training_produces_a_consistent_model(model, tmp_path):
    assert len(model.pairs) > 0
    assert not np.isin(model.pairs[:, 0], JOINT).any()  # joints enter by the limit rule
    assert 0 in model.mappings  # double stance on the left reference foot
    assert model.meta["converged"] == len(model.pairs)
    text = table7(model)
    assert "selected state variables" in text and "zmp_x" in text
    path = tmp_path / "m.npz"
    model.save(path)
    back = GssModel.load(path)
    x = np.random.default_rng(0).normal(size=113) * 0.01
    for a, b in zip(model.action_values(x), back.action_values(x), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(model.mapping(0, x)[0], back.mapping(0, x)[0])
    with pytest.raises(ValueError, match="no joint mapping for stance"):
        back.mapping(3, x)


def test_option_values_round_trip_and_a_model_without_them(model, tmp_path):
    """The controller values survive the file bit for bit; a model trained without them loads,
    says so when asked, and refuses selection=options up front."""
    import dataclasses

    assert model.options is not None and model.meta["option_features"]
    path = tmp_path / "m.npz"
    model.save(path)
    back = GssModel.load(path)
    x = np.random.default_rng(1).normal(size=113) * 0.01
    for a, b in zip(model.controller_values(x), back.controller_values(x), strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.options.gamma == model.options.gamma
    bare = tmp_path / "bare.npz"
    dataclasses.replace(model, options=None).save(bare)
    plain = GssModel.load(bare)
    assert plain.options is None
    with pytest.raises(ValueError, match="no controller"):
        plain.controller_values(x)
    with pytest.raises(ValueError, match="selection=options needs"):
        GlobalStabilizer(plain, motion=motion_targets("double", duration=1.0), selection="options")
    c = GlobalStabilizer(back, motion=motion_targets("double", duration=1.0), selection="options")
    c.command(np.zeros(6), np.zeros(6), np.zeros(6), x=x)
    assert c.current is not None and c.current[0] in ("TC", "TE", "TB")


def test_model_file_errors(tmp_path, model):
    with pytest.raises(FileNotFoundError, match="gss train"):
        GssModel.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="damaged|unreadable"):
        GssModel.load(bad)


def test_stabilizer_selects_and_logs_actions(model, tmp_path):
    path = tmp_path / "m.npz"
    model.save(path)
    seen = []

    def on_control(k, c):
        seen.append(c.decision.selected.copy())

    spec = EpisodeSpec(preset="static", seed=5, duration=1.0, controller=f"gss:{path}")
    res = run_episode(spec, on_control=on_control)
    assert res.success
    assert len(seen) == res.ticks
    assert all(set(SWING) <= set(sel) for sel in seen)  # double stance keeps the foot rows
    active = res.signals["active"][:-1]
    assert np.all(active.sum(axis=1) == 12)
    levels = res.signals["level"][:-1][active > 0]
    assert set(np.unique(levels)) <= {1, 2, 3}


def test_train_cli_and_gss_controller_name(data_dir, tmp_path, capsys):
    out = tmp_path / "model.npz"
    assert (
        main(
            [
                "train",
                str(data_dir),
                "--out",
                str(out),
                "--features",
                "3",
                "--width",
                "1.0",
                "--threshold",
                "0.1",
                "--map-features",
                "2",
                "--tracking-weight",
                "0.5",
                "--selection",
                "options",
                "--home",
                "TC2",
                "--floor",
                "0.3",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "transitions from 6 episodes" in text and "wrote" in text
    trained = GssModel.load(out)
    # The Table 7 rows count actions, the convergence line value functions: both say so.
    rows = re.search(r"^(\d+) actions with value functions", text, re.M)
    fns = re.search(r"^(\d+) value functions .* over the (\d+) actions above\), (\d+) ", text, re.M)
    assert rows and fns, text
    assert int(rows.group(1)) == int(fns.group(2)) == len(set(trained.pairs[:, 0].tolist()))
    assert int(fns.group(1)) == len(trained.pairs) and int(fns.group(3)) <= len(trained.pairs)
    meta = trained.meta
    assert meta["episodes"] == 6 and json.dumps(meta)
    assert meta["config"]["map_features"] == 2 and meta["config"]["tracking_weight"] == 0.5
    assert all(len(f) == 2 for m in meta["mapping_features"].values() for f in m.values())
    # the run-time defaults written with the model, and the options that override them
    assert (meta["selection"], meta["home"], meta["floor"]) == ("options", "TC2", 0.3)
    assert f"runs as gss:{out}?selection=options&home=TC2&floor=0.3 unless" in text
    c = make_controller(f"gss:{out}", motion=motion_targets("double", duration=1.0))
    assert isinstance(c, GlobalStabilizer)
    assert (c.selection_kind, c.home) == ("options", ("TC", 2))
    assert c.floor_value == pytest.approx(0.3 / (1 - c.learned.options.gamma))
    told = make_controller(f"gss:{out}?selection=controllers&home=none&floor=0")
    assert (told.selection_kind, told.home, told.floor_value) == ("controllers", None, None)
    with pytest.raises(ValueError, match="needs the system variables"):
        c.command(np.zeros(6), np.zeros(6), np.zeros(6))


@pytest.mark.long
@pytest.mark.skipif(not default_model_path().exists(), reason="no embedded model yet")
def test_embedded_model_stands_20s_in_process():
    res = run_episode(EpisodeSpec(preset="table9-row1", seed=3, duration=20.0, controller="gss"))
    assert res.success, res.failure_reason
    assert res.ticks == 4000


def test_values_favouring_one_controller_reproduce_it(model, tmp_path, monkeypatch):
    """The run-time path adds nothing of its own: if the values single out TC at level 1, the
    learned stabilizer's commands are TC1's (same formulas, control law and limit rule)."""
    from gss.control.controllers import selection

    path = tmp_path / "m.npz"
    model.save(path)

    def favour_tc1(self, x):
        v = np.zeros((35, 3))
        v[selection("TC"), 0] = 10.0
        return v, np.ones((35, 3), dtype=bool)

    monkeypatch.setattr(GssModel, "action_values", favour_tc1)
    spec = dict(preset="sim-tilt", seed=1003, duration=2.5, impact="platform")
    b = run_episode(EpisodeSpec(**spec, controller="TC1"))
    a = run_episode(EpisodeSpec(**spec, controller=f"gss:{path}?selection=families"))
    assert a.ticks == b.ticks
    np.testing.assert_array_equal(a.signals["active"], b.signals["active"])
    np.testing.assert_allclose(a.signals["command_pos"], b.signals["command_pos"], atol=1e-9)
    # free selection stacks the same rows sorted: equal up to rounding until the first joint
    # limit swap (whose tie-break depends on the row order)
    a = run_episode(EpisodeSpec(**spec, controller=f"gss:{path}?selection=free&omega=0"))
    swaps = np.flatnonzero(b.signals["active"][:, :12].any(axis=1))
    upto = swaps[0] if len(swaps) else b.ticks
    assert upto > 100
    np.testing.assert_array_equal(a.signals["active"][:upto], b.signals["active"][:upto])
    np.testing.assert_allclose(
        a.signals["command_pos"][:upto], b.signals["command_pos"][:upto], atol=1e-9
    )
