"""The learned joint mapping against pinocchio's analytic rows on held-out episodes (Eq. 24).

Held-out episodes are run with random controller switching; every tick the model's b_i(x) for
the actions it learned is compared with the task model's row (cosine similarity, sign included).
In double stance the data cannot determine a row fully: the six foot-constraint actions are
always selected there, so θ̈ stays in the null space N of their rows and only b_i N is
identifiable. Both figures are reported: the raw cosine and the cosine of the rows projected
onto N (the part that acts on the robot while both feet hold).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gss.control.actions import ACTION_NAMES, SWING
from gss.control.targets import stance_code
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.model import GssModel
from gss.learning.rbf_mapping import cosine_similarity


@dataclass
class MappingReport:
    actions: list[str]
    raw: np.ndarray  # (ticks, actions) cosine, NaN where the action has no network
    projected: np.ndarray  # same, in the identifiable subspace (double stance), else raw

    def medians(self) -> dict[str, tuple[float, float]]:
        """Per action (raw, in N); NaN in N for the constraint rows themselves (double stance)."""
        return {
            a: (_median(self.raw[:, i]), _median(self.projected[:, i]))
            for i, a in enumerate(self.actions)
            if np.isfinite(self.raw[:, i]).any()
        }

    def text(self) -> str:
        lines = [f"{'action':14s} {'cosine':>8s} {'in N':>8s}"]
        lines += [f"{a:14s} {r:8.3f} {p:8.3f}" for a, (r, p) in self.medians().items()]
        lines.append(
            f"{'median':14s} {np.nanmedian(self.raw):8.3f} {np.nanmedian(self.projected):8.3f}"
        )
        return "\n".join(lines)


def _median(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else float("nan")


def check_mapping(model: GssModel, specs: list[EpisodeSpec]) -> MappingReport:
    """Cosines of learned vs analytic rows over every tick of the given episodes."""
    raw_rows, proj_rows = [], []

    def on_control(k: int, ctrl) -> None:
        x = ctrl.last_x
        code = stance_code(ctrl.motion.target(k).stance)
        if code not in model.mappings:
            return
        b, _, avail = model.mapping(code, x)
        ref = ctrl.state.B
        r = np.where(avail, cosine_similarity(b, ref), np.nan)
        if code in (0, 1):  # double stance: project out the constraint rows
            _, _, vt = np.linalg.svd(ref[SWING])
            n = vt[len(SWING) :].T @ vt[len(SWING) :]
            p = np.where(avail, cosine_similarity(b @ n, ref @ n), np.nan)
            p[SWING] = np.nan
        else:
            p = r
        raw_rows.append(r)
        proj_rows.append(p)

    for spec in specs:
        run_episode(spec, on_control=on_control)
    mapped = sorted({int(j) for m in model.mappings.values() for j in m.actions})
    raw = np.array(raw_rows)[:, mapped] if raw_rows else np.empty((0, len(mapped)))
    proj = np.array(proj_rows)[:, mapped] if proj_rows else np.empty((0, len(mapped)))
    return MappingReport([ACTION_NAMES[j] for j in mapped], raw, proj)
