"""`gss check-mapping`: the learned rows against pinocchio's on held-out episodes."""

from __future__ import annotations

import dataclasses

import numpy as np

from gss.cli import main
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel
from gss.studies.mapping_check import check_mapping


def _specs(motion: str) -> list[EpisodeSpec]:
    return [EpisodeSpec("table9-row1", 5000, 1.0, None, True, True, "switch", motion)]


def test_embedded_mapping_points_along_the_analytic_rows():
    """The embedded model's rows agree with pinocchio's; negated rows score the opposite sign."""
    model = GssModel.load(None)
    rep = check_mapping(model, _specs("double"))
    assert rep.raw.shape[0] == 200 and rep.raw.shape[1] == len(rep.actions)
    assert np.nanmax(np.abs(rep.raw)) <= 1.0 + 1e-9
    good = float(np.nanmedian(rep.projected))
    assert good > 0.6  # the embedded model measured 0.88 on sim-tilt; a broken path ≈ 0
    flipped = dataclasses.replace(
        model,
        mappings={
            c: dataclasses.replace(m, rows=-m.rows, bias=-m.bias) for c, m in model.mappings.items()
        },
    )
    bad = check_mapping(flipped, _specs("double"))
    np.testing.assert_allclose(np.nanmedian(bad.projected), -good, atol=1e-6)


def test_check_mapping_command_takes_a_list_of_motions(capsys):
    assert (
        main(["check-mapping", "--motion", "double,single", "--episodes", "1", "--duration", "0.5"])
        == 0
    )
    out = capsys.readouterr().out
    assert "# double" in out and "# single" in out and out.count("median") == 2
    assert main(["check-mapping", "--motion", "hopping"]) == 2
    assert "unknown motion" in capsys.readouterr().err
