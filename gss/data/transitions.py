"""Transitions ⟨x, I, Δθ̈, r, x'⟩ from episodes' per-tick signals (docs/design.md#transitions).

One builder serves training from recordings, the parquet datasets and the tests, so the rule for
which ticks pair up is written once: tick t pairs with t+1 of the same episode (never across
episodes), and the transition into the failure tick is terminal: its r = −100 (Eq. 19) is the
whole future, nothing is bootstrapped from the fallen state. Signals use the names of the
one-process runner's arrays (`gss.episode`), which the recording readers also return.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

# The per-tick signals a transition needs; every recording reader returns at least these.
TRANSITION_SIGNALS = ("x", "active", "level", "ddtheta", "q", "stance", "reward", "failed")


@dataclass
class Transitions:
    """Rows are transitions; `episode` numbers them by the order their episodes were added."""

    x: np.ndarray  # (n, 113) state at t
    x_next: np.ndarray  # (n, 113) state at t+1 (= x at a terminal failure)
    active: np.ndarray  # (n, 35) 0/1: the actions selected at t (A)
    level: np.ndarray  # (n, 35) formula level 1..3 of each active action (0: none) — with A, I
    ddtheta: np.ndarray  # (n, 12) the joint accelerations commanded at t (Δθ̈)
    q: np.ndarray  # (n, 35) the adjustments of every action at t
    stance: np.ndarray  # (n,) stance code at t (gss.control.targets.STANCES)
    reward: np.ndarray  # (n,) Eq. 19 at t+1 (−100 at a failure)
    terminal: np.ndarray  # (n,) bool
    episode: np.ndarray  # (n,) int
    tick: np.ndarray  # (n,) int, the tick t within its episode

    def __len__(self) -> int:
        return len(self.reward)

    @property
    def n_episodes(self) -> int:
        return int(self.episode.max()) + 1 if len(self.episode) else 0


def episode_rows(signals: Mapping[str, np.ndarray], failed: bool | None = None) -> dict:
    """The transition columns of one episode's signals (all arrays, no episode id yet).

    The control tick t acts on x_t; the reward of the transition is the one observed at t+1
    (Eq. 19 on the state the action led to), −100 if t+1 is the failure.
    """
    missing = [k for k in TRANSITION_SIGNALS if k not in signals]
    if missing:
        raise ValueError(f"episode signals lack {missing} (recorded without the estimator?)")
    n = len(signals["reward"])
    if failed is None:
        failed = bool(np.asarray(signals["failed"])[-1]) if n else False
    t = np.arange(max(n - 1, 0))
    nxt = t + 1
    term = np.zeros(len(t), dtype=bool)
    if failed and len(t):
        term[-1] = True
    x = np.asarray(signals["x"], dtype=float)
    return {
        "x": x[t],
        "x_next": x[nxt],
        "active": np.asarray(signals["active"])[t].astype(np.int8),
        "level": np.asarray(signals["level"])[t].astype(np.int8),
        "ddtheta": np.asarray(signals["ddtheta"], dtype=float)[t],
        "q": np.asarray(signals["q"], dtype=float)[t],
        "stance": np.asarray(signals["stance"])[t].astype(np.int8),
        "reward": np.asarray(signals["reward"], dtype=float)[nxt],
        "terminal": term,
        "tick": t.astype(np.int64),
    }


def build_transitions(episodes: Iterable[Mapping[str, np.ndarray]]) -> Transitions:
    """Concatenate the transitions of several episodes' signals, numbering the episodes 0, 1, …"""
    parts = []
    for i, sig in enumerate(episodes):
        rows = episode_rows(sig)
        rows["episode"] = np.full(len(rows["reward"]), i, dtype=np.int64)
        parts.append(rows)
    if not parts:
        raise ValueError("no episodes to build transitions from")
    return Transitions(**{k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
