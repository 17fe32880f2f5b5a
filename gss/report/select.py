"""Which episodes a figure is drawn from, and the words that say so in its caption.

The paper's figures show the learned stabilizer; a run may lack it (or a motion, or impacts),
so every choice falls back in a fixed order and the caption names what was used instead.
"""

from __future__ import annotations

from collections.abc import Sequence

from gss.catalog import MOTIONS
from gss.report.rundir import EpisodeRef, is_gss


def motions_of(refs: Sequence[EpisodeRef]) -> list[str]:
    names = list(dict.fromkeys(r.motion for r in refs))
    return [m for m in MOTIONS if m in names] + [m for m in names if m not in MOTIONS]


def pick(refs: Sequence[EpisodeRef], k: int, prefer_impact: str | None = None) -> list:
    """Up to k episodes: gss ones if any, recorded first, the preferred impact first (else
    alternating impacts for variety), then by seed."""
    pool = [r for r in refs if is_gss(r.controller)] or list(refs)
    pool.sort(
        key=lambda r: (
            r.recording is None,
            prefer_impact is not None and r.impact != prefer_impact,
            r.seed,
            r.impact,
            r.controller,
        )
    )
    if prefer_impact is None:  # round robin over impacts, keeping the order within each
        by_imp: dict[str, list[EpisodeRef]] = {}
        for r in pool:
            by_imp.setdefault(r.impact, []).append(r)
        pool = [q for row in _zip_longest(list(by_imp.values())) for q in row]
    return pool[:k]


def _zip_longest(lists: list[list]) -> list[list]:
    n = max((len(x) for x in lists), default=0)
    return [[x[i] for x in lists if i < len(x)] for i in range(n)]


def describe(refs: Sequence[EpisodeRef]) -> str:
    ctrls = sorted({r.controller for r in refs})
    return ", ".join(ctrls[:4]) + (" …" if len(ctrls) > 4 else "")


def map_source(refs: Sequence[EpisodeRef]) -> tuple[list[EpisodeRef], str]:
    """Fig. 15's sample: gss, single-leg stance, with platform impact — or the nearest there is."""
    gss = [r for r in refs if is_gss(r.controller)]
    tries = (
        (
            [r for r in gss if r.motion == "single" and r.impact != "none"],
            "gss, single-leg stance with impact",
        ),
        ([r for r in gss if r.motion == "single"], "gss, single-leg stance (no impact episodes)"),
        (gss, "gss, all motions (no single-leg stance episodes)"),
        ([r for r in refs if r.motion == "single" and r.impact != "none"], None),
        (list(refs), None),
    )
    for chosen, text in tries:
        if chosen:
            if text is None:
                motions = ", ".join(motions_of(chosen))
                text = f"no gss episodes: {describe(chosen)} on {motions}"
            return chosen, text
    return [], "no episodes"
