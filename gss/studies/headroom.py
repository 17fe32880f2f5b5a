"""What a state-feedback switcher can gain over the best controller (docs/design.md#headroom).

The oracle (the best controller per seed) knows each seed's future; a stabilizer that picks a
controller from the state cannot. What it can gain is measured from states the best controller
(the "base") visits: at a checkpoint, each alternative Table 5 controller takes over for a
window and then hands back to the base, under K platform futures drawn independently from that
state (platform_sim.futures); the base itself runs the same K futures. The paired difference of
discounted returns (Eq. 19, the learner's γ and failure reward) over the futures says whether
some alternative is better from there, and by how much: Q(s, c) − V(s) of one policy-improvement
step. The improved policy acts on those estimates along its own episode (the seed's actual
future, which the rollouts never see): at each decision it runs the alternative whose estimated
gain is largest with its 95 % interval above a minimum gain, else the base (rule "gain"), or
only one that stands in significantly more of the futures than the base (rule "rescue"). Its
success rate against the base's on the same seeds is the ceiling this study reports.

The minimum gain matters: the futures are paired, so return differences of a few hundredths
(slightly better joint tracking, no fall avoided) come out "significant"; a fall within the
rollout costs the failure reward discounted from its tick, 2 to 200 units against about 100 for
standing the whole horizon, so the default of 1 unit counts only changes that move falls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gss.episode.branching import EpisodeCursor
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from gss.learning.train import TrainConfig, weighted_reward
from gss.learning.values import discount
from gss.studies.paired import mcnemar_p, mean_interval
from gss.studies.ranking_check import discounted_return, window_ticks
from platform_sim.futures import branch
from robot_io.pybullet_plant import PlantConfig, PybulletPlant

GAMMA = discount(TrainConfig().horizon)  # what the learned values discount with
TRACKING_WEIGHT = TrainConfig().tracking_weight
MIN_GAIN = 1.0  # return units an alternative must gain, at the interval's low end
# The improved policy's switch rule: "gain", the alternative whose return gain is above the
# minimum (`BranchPoint.best_better`); "rescue", only one that stands in significantly more of
# the futures than the base (`BranchPoint.best_rescue`).
RULES = ("gain", "rescue")
PHASE_BIN = 0.2  # s: the width of a gait phase bin in the price by phase


@dataclass(frozen=True)
class HeadroomJob:
    """One episode of the base controller (spec.controller) and its branch points (picklable)."""

    spec: EpisodeSpec
    candidates: tuple[str, ...]  # the alternatives (the base is always rolled out too)
    futures: int = 8  # K independent platform futures per branch point
    every: float = 1.0  # s between branch points
    start: float = 0.5  # s of the first
    window: float = 0.5  # s an alternative holds before the base takes back
    horizon: float | None = None  # s of each rollout (None: until γ^n ≤ 0.01)
    policy: bool = False  # run the improved policy instead of the base between branch points
    before_fall: float | None = None  # base runs only: the last S s before the base falls
    min_gain: float = MIN_GAIN
    # roll the alternatives out only where the base falls in some future: where it stands in
    # all of them no alternative avoids a fall, and tracking alone gains less than the minimum
    screen: bool = True
    rule: str = "gain"  # what the improved policy switches on (RULES)

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ValueError(f"rule must be one of {RULES}, got {self.rule!r}")


@dataclass
class BranchPoint:
    """Rollouts from one state: row 0 is the base, then each alternative; a column per future."""

    seed: int
    tick: int
    names: list[str]
    returns: np.ndarray  # (C, K) discounted returns
    fell: np.ndarray  # (C, K) bool: fell within the rollout
    chosen: str | None = None  # what the improved policy ran from here (policy runs)
    min_gain: float = MIN_GAIN
    # where in its gait the base was: "single" or "double" support ("" not known, e.g. a
    # journal of an earlier version), and for how long, on its own motion clock
    support: str = ""
    support_s: float = float("nan")

    def gains(self) -> np.ndarray:
        """(C − 1, 3): each alternative's mean paired gain over the base and its 95 % interval."""
        d = self.returns[1:] - self.returns[0]
        return np.array([mean_interval(row) for row in d]).reshape(-1, 3)

    def best_better(self, corrected: bool = False) -> int | None:
        """Index (into names) of the alternative with the largest gain whose interval is above
        the minimum gain, or None; `corrected` widens each interval for the number of
        alternatives (Bonferroni)."""
        if len(self.names) < 2:
            return None
        d = self.returns[1:] - self.returns[0]
        level = 1.0 - 0.05 / (len(d) if corrected else 1)
        g = np.array([mean_interval(row, level) for row in d]).reshape(-1, 3)
        ok = np.flatnonzero(g[:, 1] > self.min_gain)
        return None if ok.size == 0 else int(ok[np.argmax(g[ok, 0])]) + 1

    def _significantly(self, more: bool) -> np.ndarray:
        """Indices (into names) of the alternatives that stand in more (or fewer) futures than
        the base, the difference significant (one-sided exact test on the futures where
        exactly one of the two fell)."""
        base = ~self.fell[0]
        alt = ~self.fell[1:]
        wins, losses = (alt & ~base).sum(axis=1), (~alt & base).sum(axis=1)
        if not more:
            wins, losses = losses, wins
        ok = [
            i + 1
            for i, (w, n) in enumerate(zip(wins.tolist(), losses.tolist(), strict=True))
            if w > n and mcnemar_p(w, n) / 2 < 0.05
        ]
        return np.array(ok, dtype=int)

    def rescuers(self) -> np.ndarray:
        """The alternatives that stand in significantly more futures than the base."""
        return self._significantly(more=True)

    def harmers(self) -> np.ndarray:
        """The alternatives that stand in significantly fewer futures than the base: where a
        switch to them would lose what the base keeps."""
        return self._significantly(more=False)

    def best_rescue(self) -> int | None:
        """The rescuer that stands in the most futures (then: the largest mean gain), or None."""
        ok = self.rescuers()
        if ok.size == 0:
            return None
        stands = (~self.fell[ok]).sum(axis=1)
        gain = (self.returns[ok] - self.returns[0]).mean(axis=1)
        return int(ok[np.lexsort((-gain, -stands))[0]])

    def row(self) -> dict:
        g = self.gains()
        b = self.best_better()
        return {
            "seed": self.seed,
            "tick": self.tick,
            "base": self.names[0],
            "base_return": float(self.returns[0].mean()),
            "base_stands": float(1.0 - self.fell[0].mean()),
            "best_alternative": self.names[1 + int(np.argmax(g[:, 0]))] if len(g) else "",
            "best_gain": float(g[:, 0].max()) if len(g) else 0.0,
            "better": "" if b is None else self.names[b],
            "better_gain": float(g[b - 1, 0]) if b is not None else 0.0,
            "better_stands": float(1.0 - self.fell[b].mean()) if b is not None else np.nan,
            "better_corrected": self.best_better(corrected=True) is not None,
            "chosen": self.chosen or "",
            "returns": ";".join(" ".join(f"{v:.4f}" for v in r) for r in self.returns),
            "fell": ";".join("".join("1" if f else "0" for f in r) for r in self.fell),
            "names": " ".join(self.names),
            "support": self.support,
            "support_s": round(self.support_s, 3),
        }

    def phase(self, bin_s: float = PHASE_BIN) -> str | None:
        """The gait phase bin of the state ("single 0.2–0.4 s": that long into single support),
        or None where it is not known."""
        if not self.support or not np.isfinite(self.support_s):
            return None
        lo = np.floor(self.support_s / bin_s + 1e-9) * bin_s
        return f"{self.support} {lo:.1f}–{lo + bin_s:.1f} s"


@dataclass
class HeadroomResult:
    seed: int
    success: bool  # the run's: the base's, or the improved policy's (policy runs)
    ticks: int
    base_success: bool  # the base alone on this seed
    points: list[BranchPoint] = field(default_factory=list)
    switches: int = 0  # decisions where the improved policy ran an alternative


class Rollouts:
    """Branches one cursor's state through a second cursor of the same episode."""

    def __init__(self, job: HeadroomJob, plant: PybulletPlant) -> None:
        self.job = job
        dt = plant.config.control_dt
        self.window = max(1, round(job.window / dt))
        self.horizon = window_ticks(GAMMA) if job.horizon is None else round(job.horizon / dt)
        self.other = EpisodeCursor(job.spec, plant)

    def at(self, cursor: EpisodeCursor) -> BranchPoint:
        """Every candidate and the base under the same K futures from the cursor's state."""
        job, k = self.job, cursor.k
        base = job.spec.controller
        names = [base, *[c for c in job.candidates if c != base]]
        futures = [
            branch(cursor.traj, k, np.random.default_rng([job.spec.seed, k, j, 0x4EAD]))
            for j in range(job.futures)
        ]
        returns = np.zeros((len(names), job.futures))
        fell = np.zeros((len(names), job.futures), dtype=bool)
        saved = cursor.save()
        try:
            for i, name in enumerate(names):
                if i == 1 and job.screen and not fell[0].any():
                    names, returns, fell = names[:1], returns[:1], fell[:1]
                    break
                for j, future in enumerate(futures):
                    self.other.load(saved, name, future)
                    returns[i, j], fell[i, j] = self._rollout(base)
        finally:
            cursor.plant.restore(saved.plant)
            cursor.discard(saved)
        support, age = gait_phase(cursor)
        return BranchPoint(job.spec.seed, k, names, returns, fell, None, job.min_gain, support, age)

    def _rollout(self, base: str) -> tuple[float, bool]:
        c = self.other
        rewards, fell = [], False
        for i in range(self.horizon):
            if i == self.window:
                c.switch(base)
            if c.done:
                break
            r, fell = c.advance()
            rewards.append(r)
            if fell:
                break
        r = np.asarray(rewards)
        terminal = np.zeros(len(r), dtype=bool)
        if len(r):
            terminal[-1] = fell
        return discounted_return(weighted_reward(r, terminal, TRACKING_WEIGHT), GAMMA), fell


def gait_phase(cursor: EpisodeCursor) -> tuple[str, float]:
    """The support the cursor's controller commands next and how long it has lasted (s)."""
    ctrl = cursor.controller
    return ("double" if len(ctrl.stance) == 2 else "single"), ctrl.stance_age()


def branch_ticks(job: HeadroomJob, n: int, horizon: int, dt: float) -> list[int]:
    """Branch points: every `every` s from `start`, each with a whole rollout before the end."""
    first, step = max(1, round(job.start / dt)), max(1, round(job.every / dt))
    return list(range(first, n - horizon + 1, step))


def run_headroom(job: HeadroomJob, plant: PybulletPlant | None = None) -> HeadroomResult:
    """The base's episode with its branch points, or (job.policy) the improved policy's."""
    own = plant is None
    plant = plant or PybulletPlant(PlantConfig(sensor_noise=job.spec.sensor_noise))
    try:
        if job.policy and job.every < job.window:
            raise ValueError("the improved policy decides again only after a whole window")
        dt = plant.config.control_dt
        # the base alone first (before the cursors: every cursor resets the plant)
        fall = _fall_tick(job.spec, plant)
        rollouts = Rollouts(job, plant)
        cursor = EpisodeCursor(job.spec, plant)
        marks = set(branch_ticks(job, cursor.n, rollouts.horizon, dt))
        if job.before_fall is not None and not job.policy:
            back = round(job.before_fall / dt)
            marks = set() if fall is None else {m for m in marks if fall - back <= m < fall}
        base = job.spec.controller
        result = HeadroomResult(job.spec.seed, False, 0, fall is None)
        hand_back = -1
        while not cursor.done:
            if cursor.k == hand_back:
                cursor.switch(base)
            if cursor.k in marks:
                point = rollouts.at(cursor)
                if job.policy:
                    b = point.best_better() if job.rule == "gain" else point.best_rescue()
                    point.chosen = base if b is None else point.names[b]
                    if b is not None:
                        cursor.switch(point.chosen)
                        hand_back = cursor.k + rollouts.window
                        result.switches += 1
                result.points.append(point)
            cursor.advance()
        result.success, result.ticks = not cursor.failed, cursor.k
        return result
    finally:
        if own:
            plant.close()


def _fall_tick(spec: EpisodeSpec, plant: PybulletPlant) -> int | None:
    """The tick the base alone falls at on this seed (None: it stands)."""
    result = run_episode(spec, plant=plant, estimate=False)
    return None if result.success else result.ticks


DETOUR_COUNTS = (
    "points",
    "rescues",
    "harms",
    "safe_points",
    "falls_where_safe",
    "safe_futures",
    "futures_fallen_where_safe",
)


def summarize(points: list[BranchPoint], by_phase: bool = False) -> dict:
    """Share of states where some alternative is significantly better, and by how much;
    `by_phase` adds the detours per gait phase (for a motion with a gait cycle)."""
    if not points:
        return {"branch_points": 0}
    picks = [(p, p.best_better()) for p in points]
    better = [(p, b) for p, b in picks if b is not None]
    screened = [p for p in points if len(p.names) == 1]
    corrected = [p for p in points if p.best_better(corrected=True) is not None]
    gains = np.array([p.gains()[b - 1, 0] for p, b in better])
    base_stands = np.array([1.0 - p.fell[0].mean() for p in points])
    better_stands = np.array([1.0 - p.fell[b].mean() for p, b in better])
    counts: dict[str, int] = {}
    for p, b in better:
        counts[p.names[b]] = counts.get(p.names[b], 0) + 1
    return {
        "branch_points": len(points),
        "base_only": len(screened),  # the base stood in every future: alternatives not rolled out
        "better_share": len(better) / len(points),
        "better_share_corrected": len(corrected) / len(points),
        "median_gain": float(np.median(gains)) if len(gains) else 0.0,
        "mean_gain": float(gains.mean()) if len(gains) else 0.0,
        "base_stands": float(base_stands.mean()),
        "base_stands_where_better": float(
            np.mean([1.0 - p.fell[0].mean() for p, _ in better]) if better else np.nan
        ),
        "better_stands": float(better_stands.mean()) if len(better_stands) else np.nan,
        # the return also rewards a later fall: the better alternative that also stands in
        # more of the futures than the base is the one a switcher could turn into a success
        "better_stands_more_share": float(
            np.mean([1.0 - p.fell[b].mean() > 1.0 - p.fell[0].mean() for p, b in better])
            if better
            else np.nan
        ),
        "rescue_share": float(np.mean([p.rescuers().size > 0 for p in points])),
        "better_by_controller": dict(sorted(counts.items(), key=lambda kv: -kv[1])),
        "risky_share": float(np.mean(base_stands < 1.0)),  # the base falls in some future
        "detours": detours(points),
        "detours_by_phase": detours_by_phase(points) if by_phase else {},
        "rescue_states": rescue_states(points),
    }


def rescue_states(points: list[BranchPoint]) -> list[dict]:
    """The states from which some alternative stands in significantly more futures than the
    base, with the futures each stood in: where a switcher could turn a fall into a success."""
    out = []
    for p in points:
        ok = p.rescuers()
        if ok.size == 0:
            continue
        stood = (~p.fell).sum(axis=1)
        out.append(
            {
                "seed": p.seed,
                "tick": p.tick,
                "futures": int(p.fell.shape[1]),
                "base_stood": int(stood[0]),
                "rescuers": {p.names[i]: int(stood[i]) for i in ok.tolist()},
            }
        )
    return out


def rescuers_text(state: dict) -> str:
    """ "TB1 8, FB1 8 of 8": the futures each rescuer of a `rescue_states` entry stood in."""
    alts = ", ".join(f"{name} {n}" for name, n in state["rescuers"].items())
    return f"{alts} of {state['futures']}"


def detours(points: list[BranchPoint]) -> dict[str, dict[str, int]]:
    """Per alternative, over the points where it was rolled out: how often a detour to it
    stands in significantly more futures than the base (a rescue) and how often in
    significantly fewer (a harm); and at the points where the base stood in every future, how
    many of them and of their futures it fell in. That last share is what a switcher pays per
    false alarm: the chance that a detour where the base was safe loses the episode. With
    screening the alternatives run only where the base falls somewhere, so only `--all-points`
    measures it."""
    out: dict[str, dict[str, int]] = {}
    for p in points:
        rescue, harm = set(p.rescuers().tolist()), set(p.harmers().tolist())
        safe = not p.fell[0].any()
        for i, name in enumerate(p.names[1:], start=1):
            d = out.setdefault(name, dict.fromkeys(DETOUR_COUNTS, 0))
            d["points"] += 1
            d["rescues"] += int(i in rescue)
            d["harms"] += int(i in harm)
            if safe:
                d["safe_points"] += 1
                d["falls_where_safe"] += int(p.fell[i].any())
                d["safe_futures"] += p.fell.shape[1]
                d["futures_fallen_where_safe"] += int(p.fell[i].sum())
    return out


def price(d: dict[str, int]) -> float:
    """A detour's price from its `detours` counts: the % of the futures it fell in where the
    base stood in every one (NaN where it never ran at such a state)."""
    n = d["safe_futures"]
    return 100 * d["futures_fallen_where_safe"] / n if n else float("nan")


def detours_by_phase(
    points: list[BranchPoint], bin_s: float = PHASE_BIN
) -> dict[str, dict[str, dict[str, int]]]:
    """`detours` per gait phase bin (`BranchPoint.phase`) in gait order: double support, then
    single, each by time into it; points whose phase is not known are left out. In stepping a
    detour's price changes with the phase the switch comes in."""
    known = [(label, p) for p in points if (label := p.phase(bin_s)) is not None]
    known.sort(key=lambda lp: (lp[1].support != "double", lp[1].support_s))
    bins: dict[str, list[BranchPoint]] = {}
    for label, p in known:
        bins.setdefault(label, []).append(p)
    return {label: detours(ps) for label, ps in bins.items()}
