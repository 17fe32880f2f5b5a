"""`gss model`: a model's run-time defaults shown, and changed in a copy that keeps its arrays."""

from __future__ import annotations

import numpy as np
import pytest

from gss.cli import main
from gss.learning.model import GssModel, default_model_path
from gss.learning.model_file import load_model
from gss.learning.stabilizer import GlobalStabilizer


def test_model_shows_the_embedded_models_defaults(capsys):
    assert main(["model"]) == 0
    meta = GssModel.load().meta
    out = capsys.readouterr().out
    assert f"home={meta['home']}" in out and f"selection={meta['selection']}" in out


def test_a_copy_with_another_home_keeps_every_array_and_runs_with_it(tmp_path, capsys):
    out = tmp_path / "m.npz"
    home = "stepping:TB2/TC3"
    assert main(["model", "--home", home, "--floor", "0.2", "--out", str(out)]) == 0
    assert f"home={home}&floor=0.2" in capsys.readouterr().out
    arrays, meta = load_model(out)
    original, original_meta = load_model(default_model_path())
    assert arrays.keys() == original.keys()
    for key, value in original.items():
        np.testing.assert_array_equal(arrays[key], value)
    changed = {k for k in meta if meta.get(k) != original_meta.get(k)}
    assert changed == {"home", "floor"}
    st = GlobalStabilizer(str(out))
    assert st.homes == {("stepping", False): ("TB", 2), (None, False): ("TC", 3)}


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--home", "single+impacts:FC2/TC1"], "give --out"),
        (["--out", "x.npz"], "--out needs a default to change"),
        (["--home", "double:FB1", "--out", "x.npz"], "FB1 does not apply to double"),
        (["--floor", "2", "--out", "x.npz"], "--floor"),
    ],
)
def test_model_refuses_what_it_cannot_do_and_writes_nothing(
    tmp_path, monkeypatch, args, needle, capsys
):
    monkeypatch.chdir(tmp_path)
    assert main(["model", *args]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_model_never_replaces_a_file(tmp_path, capsys):
    out = tmp_path / "mine.npz"
    out.write_bytes(b"a user's file")
    assert main(["model", "--home", "TC2", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert out.read_bytes() == b"a user's file"
