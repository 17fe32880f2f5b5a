"""The embedded stabilizer's home per cell on one leg: TC1 until the platform's first impact,
FC2 from then on (docs/design.md#home-per-cell), in a real episode on the plant."""

from __future__ import annotations

import pytest

from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.model import default_model_path


@pytest.mark.skipif(not default_model_path().exists(), reason="no embedded model")
@pytest.mark.parametrize("impact", ["platform", "none"])
def test_the_embedded_stabilizer_takes_fc2_home_at_the_first_impact_on_one_leg(impact):
    runs: list[tuple[int, bool, tuple[str, int] | None]] = []
    spec = EpisodeSpec(
        preset="sim-tilt", seed=1000, duration=2.0, controller="gss", motion="single", impact=impact
    )
    res = run_episode(spec, on_control=lambda k, c: runs.append((k, c.impacted, c.current)))
    assert res.success, res.failure_reason
    before = [cur for _, seen, cur in runs if not seen]
    after = [cur for _, seen, cur in runs if seen]
    assert set(before) == {("TC", 1)}  # lift-off and single stance on TC1 until the jolt
    if impact == "none":
        assert not after
    else:
        # this seed's first impact comes 1.3 s into the platform's motion; from the tick it is
        # seen on, FC2 runs (its value is above the floor there, so the home is kept)
        assert after and set(after) == {("FC", 2)}
        first = next(k for k, seen, _ in runs if seen)
        assert 0.5 * len(runs) < first < len(runs) - 1
