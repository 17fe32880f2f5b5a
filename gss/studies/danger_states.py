"""Can the state tell where the best controller is about to fall? (docs/design.md#danger-states)

A switcher that beats the best controller has to leave it at the few states from which it falls
in most platform futures and another controller does not (docs/design.md#headroom). A value
learned from the data's own returns sees those states as ordinary (docs/design.md#fall-warning).
This study asks the same of labels made by rollouts: a `gss headroom --policy` run gives
every decision point the share of K futures in which the base stood; a point is a danger point
where the base stands in at most `--stands` of them. The state x there is read from the base's
own recordings of the same seeds (the policy's trajectory is the base's up to its first switch,
so a seed's later points are left out). An L2-penalised logistic classifier over chosen
variables (and their magnitudes: a tilt either way) is fitted and scored out of fold, the folds
by seed, and the study reports the out-of-fold AUC, how many safe points it flags when it flags
half of the danger points, and where the policy's own switch states rank among all points.

`--switch-to C` then runs the switcher such a classifier makes, cross-fitted: each seed's
episode runs the base and, at the policy's decision ticks, hands over to C for the policy's
window wherever the classifier fitted on the other folds scores the state in the top `--top`
of its training points; paired with the base on the same seeds (the journal's base outcomes).

Run: python -m gss.studies.danger_states RECORDINGS... --journal HEADROOM_OUT
         [--variables platform.th1,platform.th2,...] [--stands 2] [--penalty 0.01] [--folds 5]
         [--switch-to FB1 [--top 0.05] [--workers 2]]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from gss.catalog import CONTROLLER_NAMES
from gss.estimation.system_variables import VARIABLE_NAMES
from gss.studies.headroom import HeadroomJob
from gss.studies.ranking_report import separation_auc

DEFAULT_VARIABLES = ("platform.th1", "platform.th2", "dplatform.th1", "dplatform.th2")


@dataclass
class DecisionPoints:
    """The policy's decision points on the base's trajectory: state, the share of futures the
    base stood in, the seed, and whether the policy switched there."""

    x: np.ndarray  # (n, 113)
    stands: np.ndarray  # (n,) share of the K futures
    seed: np.ndarray  # (n,) int
    switched: np.ndarray  # (n,) bool


def decision_points(
    results: list[dict], states: dict[int, tuple[np.ndarray, np.ndarray]]
) -> DecisionPoints:
    """Points of the journal's results (`gss headroom --policy`) whose seed has a recording
    (`states`: seed → (ticks, x)), in time order, up to and including the first switch."""
    xs, stands, seeds, switched = [], [], [], []
    for r in results:
        if r.get("seed") not in states:
            continue
        ticks, x = states[r["seed"]]
        for p in sorted(r.get("points", []), key=lambda p: p["tick"]):
            i = int(np.searchsorted(ticks, p["tick"]))
            if i >= len(ticks) or ticks[i] != p["tick"]:
                break  # beyond the recording: the base fell before this tick
            away = bool(p.get("chosen")) and p["chosen"] != p["base"]
            xs.append(x[i])
            stands.append(float(p["base_stands"]))
            seeds.append(int(r["seed"]))
            switched.append(away)
            if away:
                break
    width = next(iter(states.values()))[1].shape[1] if states else len(VARIABLE_NAMES)
    return DecisionPoints(
        np.array(xs).reshape(-1, width),
        np.array(stands, dtype=float),
        np.array(seeds, dtype=int),
        np.array(switched, dtype=bool),
    )


def design(x: np.ndarray, variables: list[int]) -> np.ndarray:
    """The chosen variables and their magnitudes, side by side."""
    z = x[:, variables]
    return np.concatenate([z, np.abs(z)], axis=1)


def fit_logistic(z: np.ndarray, y: np.ndarray, penalty: float) -> np.ndarray:
    """Weights (last: the intercept) of a logistic classifier of y from standardised z, the two
    classes weighted equally (danger points are rare), with an L2 penalty on all but the
    intercept."""
    z1 = np.concatenate([z, np.ones((len(z), 1))], axis=1)
    pos = float(y.mean())
    if not 0.0 < pos < 1.0:
        raise ValueError("the labels need both classes")
    w_row = np.where(y, 0.5 / pos, 0.5 / (1.0 - pos)) / len(y)
    yf = y.astype(float)

    def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
        s = z1 @ w
        nll = np.logaddexp(0.0, s) - yf * s  # −log p(y | s), stable either side
        g = z1.T @ (w_row * (1.0 / (1.0 + np.exp(-s)) - yf))
        g[:-1] += 2.0 * penalty * w[:-1]
        return float(w_row @ nll + penalty * w[:-1] @ w[:-1]), g

    return minimize(loss, np.zeros(z1.shape[1]), jac=True, method="L-BFGS-B").x


def _fold_fits(
    z: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int, penalty: float, seed: int = 0
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per fold: its groups, its rows, and the (mean, scale, weights) fitted without it — the
    groups shuffled by `seed` and split into `folds`, standardised on the training part."""
    ids = np.unique(groups)
    np.random.default_rng(seed).shuffle(ids)
    for part in np.array_split(ids, folds):
        test = np.isin(groups, part)
        mu, sd = z[~test].mean(axis=0), z[~test].std(axis=0)
        sd[sd == 0.0] = 1.0
        yield part, test, mu, sd, fit_logistic((z[~test] - mu) / sd, y[~test], penalty)


def danger_score(
    z: np.ndarray, mean: np.ndarray, scale: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """The classifier's logit of rows of `design` output (weights' last: the intercept)."""
    return (z - mean) / scale @ weights[:-1] + weights[-1]


def out_of_fold_scores(
    z: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int, penalty: float, seed: int = 0
) -> np.ndarray:
    """Each point's danger score from a classifier fitted without its group (seed)."""
    score = np.empty(len(y))
    for _, test, mu, sd, w in _fold_fits(z, y, groups, folds, penalty, seed):
        score[test] = danger_score(z[test], mu, sd, w)
    return score


def flagged_at_recall(score: np.ndarray, y: np.ndarray, recall: float = 0.5) -> int:
    """Negatives scored at or above the threshold that flags ⌈recall · positives⌉ positives."""
    k = max(1, int(np.ceil(recall * y.sum())))
    threshold = np.sort(score[y])[::-1][k - 1]
    return int(np.sum(score[~y] >= threshold))


@dataclass(frozen=True)
class SwitcherJob:
    """One seed of the cross-fitted switcher (picklable): the base's episode and decision grid
    (`job`: a headroom policy's settings), the rescuer, and its fold's classifier."""

    job: HeadroomJob
    rescuer: str
    variables: tuple[int, ...]
    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray  # last: the intercept
    threshold: float


def fold_classifiers(
    pts: DecisionPoints, y: np.ndarray, variables: list[int], folds: int, penalty: float, top: float
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per seed: (mean, scale, weights, threshold) of the classifier fitted without the seed's
    fold (the folds of `out_of_fold_scores`), the threshold at the top `top` of its training
    points' scores."""
    z = design(pts.x, variables)
    out = {}
    for part, test, mu, sd, w in _fold_fits(z, y, pts.seed, folds, penalty):
        threshold = float(np.quantile(danger_score(z[~test], mu, sd, w), 1.0 - top))
        out.update({int(seed): (mu, sd, w, threshold) for seed in part})
    return out


def run_switcher(sj: SwitcherJob) -> dict:
    """The base's episode, handing over to the rescuer for the window at each decision tick
    where the state scores at or above the threshold (while on the base)."""
    from gss.episode.branching import EpisodeCursor
    from gss.studies.headroom import GAMMA, branch_ticks
    from gss.studies.ranking_check import window_ticks
    from robot_io.pybullet_plant import PlantConfig, PybulletPlant

    job = sj.job
    plant = PybulletPlant(PlantConfig(sensor_noise=job.spec.sensor_noise))
    try:
        dt = plant.config.control_dt
        cursor = EpisodeCursor(job.spec, plant, estimate=True)
        horizon = window_ticks(GAMMA) if job.horizon is None else round(job.horizon / dt)
        marks = set(branch_ticks(job, cursor.n, horizon, dt))
        window, back, switches = max(1, round(job.window / dt)), -1, []
        while not cursor.done:
            if cursor.k == back:
                cursor.switch(job.spec.controller)
            if cursor.k in marks and cursor.k >= back:
                z = design(cursor.x[None, :], list(sj.variables))
                if float(danger_score(z, sj.mean, sj.scale, sj.weights)[0]) >= sj.threshold:
                    cursor.switch(sj.rescuer)
                    back = cursor.k + window
                    switches.append(round(cursor.k * dt, 3))
            cursor.advance()
        return {"seed": job.spec.seed, "success": not cursor.failed, "switches": switches}
    finally:
        plant.close()


def _switcher(
    args: argparse.Namespace,
    pts: DecisionPoints,
    y: np.ndarray,
    names: list[str],
    results: list[dict],
) -> None:
    import json

    from gss.episode.spec import EpisodeSpec
    from gss.studies.paired import compare_success
    from gss.studies.runner import Task, run_tasks

    summary = args.journal / "summary.json"
    if not summary.is_file():
        raise ValueError(f"--switch-to needs the headroom run's summary.json in {args.journal}")
    st = json.loads(summary.read_text())["settings"]
    base = {int(r["seed"]): bool(r["base_success"]) for r in results if "seed" in r}
    per_seed = fold_classifiers(
        pts, y, [VARIABLE_NAMES.index(n) for n in names], args.folds, args.penalty, args.top
    )
    tasks = []
    for seed, (mu, sd, w, thr) in sorted(per_seed.items()):
        spec = EpisodeSpec(
            preset=st["preset"],
            seed=seed,
            duration=float(st["duration"]),
            impact=st["impact"],
            controller=st["controller"],
            motion=st["motion"],
        )
        job = HeadroomJob(
            spec,
            (),
            every=float(st["every"]),
            start=float(st["start"]),
            window=float(st["window"]),
            horizon=st["horizon"],
        )
        sj = SwitcherJob(
            job, args.switch_to, tuple(VARIABLE_NAMES.index(n) for n in names), mu, sd, w, thr
        )
        tasks.append(Task(str(seed), sj))
    runs = {}
    for rec in run_tasks(tasks, run_switcher, workers=args.workers, desc="switcher"):
        if not rec["ok"]:
            raise ValueError(f"seed {rec['key']}: {rec['error']}")
        runs[rec["result"]["seed"]] = rec["result"]
    seeds = sorted(runs)
    a = np.array([runs[s]["success"] for s in seeds])
    b = np.array([base[s] for s in seeds])
    cmp = compare_success(a, b)
    n_sw = sum(len(runs[s]["switches"]) for s in seeds)
    print(
        f"switcher to {args.switch_to} at the top {args.top:.0%}: {int(a.sum())}/{len(seeds)} "
        f"against {st['controller']}'s {int(b.sum())}/{len(seeds)}, {100 * cmp.difference:+.1f} "
        f"points [{100 * cmp.low:+.1f}, {100 * cmp.high:+.1f}] ({cmp.a_wins} won, {cmp.b_wins} "
        f"lost, McNemar p = {cmp.p_value:.3g}); {n_sw} switches on "
        f"{sum(1 for s in seeds if runs[s]['switches'])} seeds"
    )


def _futures(results: list[dict]) -> int:
    """K: the journal's "fell" holds one 0/1 string per rolled-out controller, base first,
    separated by ";"."""
    for r in results:
        for p in r.get("points", []):
            if p.get("fell"):
                return len(p["fell"].split(";")[0].strip())
    raise ValueError("the journal holds no decision points")


def _states(paths: list[Path]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    from gss.data.recordings import recording_files
    from gss.data.sources import load_transitions, recording_seed

    out = {}
    for f in recording_files(paths):
        seed = recording_seed(f)
        if seed is None:
            raise ValueError(f"{f}: not an episode_<seed> recording")
        tr = load_transitions([f])
        out[seed] = (tr.tick, tr.x)
    return out


def main(argv: list[str] | None = None) -> int:
    from gss.studies.runner import read_journal

    ap = argparse.ArgumentParser(prog="python -m gss.studies.danger_states")
    ap.add_argument("inputs", nargs="+", type=Path, help="the base's recordings of those seeds")
    ap.add_argument("--journal", type=Path, required=True, help="a `gss headroom --policy` run")
    ap.add_argument(
        "--variables", default=",".join(DEFAULT_VARIABLES), help="comma-separated, or all"
    )
    ap.add_argument("--stands", type=int, default=2, help="danger: the base stands in ≤ this")
    ap.add_argument("--penalty", type=float, default=0.01, help="L2 on the standardised weights")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--switch-to", help="run the cross-fitted switcher to this controller")
    ap.add_argument("--top", type=float, default=0.05, help="share of states the switcher flags")
    ap.add_argument("--workers", type=int, help="processes (default: all cores)")
    args = ap.parse_args(argv)
    if args.switch_to is not None and args.switch_to not in CONTROLLER_NAMES:
        ap.error(f"--switch-to {args.switch_to}: not a Table 5 controller")
    if not 0.0 < args.top <= 1.0:
        ap.error("--top must be in (0, 1]")
    journal = args.journal / "episodes.jsonl" if args.journal.is_dir() else args.journal
    if not journal.is_file():
        ap.error(f"--journal {args.journal}: no headroom journal there")
    names = list(VARIABLE_NAMES) if args.variables == "all" else args.variables.split(",")
    unknown = [n for n in names if n not in VARIABLE_NAMES]
    if unknown:
        ap.error(f"unknown variables {unknown} (see gss.estimation.system_variables)")
    results = [rec.get("result") or {} for rec in read_journal(journal).values()]
    try:
        pts = decision_points(results, _states(args.inputs))
        futures = _futures(results)
    except (ValueError, FileNotFoundError) as err:
        ap.error(str(err))
    if not len(pts.seed):
        ap.error("no decision point of the journal has a recording of its seed among the inputs")
    y = pts.stands * futures <= args.stands + 1e-9
    seeds_with = len(set(pts.seed[y].tolist()))
    print(
        f"{len(y)} decision points on {len(set(pts.seed.tolist()))} seeds; danger (the base stands "
        f"in ≤ {args.stands} of {futures} futures): {int(y.sum())} on {seeds_with} seeds; "
        f"the policy switched at {int(pts.switched.sum())} ({int((pts.switched & y).sum())} danger)"
    )
    if y.sum() < args.folds or (~y).sum() < args.folds:
        ap.error("too few danger or safe points for that many folds")
    z = design(pts.x, [VARIABLE_NAMES.index(n) for n in names])
    try:
        score = out_of_fold_scores(z, y, pts.seed, args.folds, args.penalty)
    except ValueError as err:  # a fold's training part without danger points
        ap.error(f"{err}: fewer folds, or more seeds")
    flagged = flagged_at_recall(score, y)
    what = f"all {len(names)} variables" if args.variables == "all" else ", ".join(names)
    print(
        f"over {what} (and their magnitudes): out-of-fold AUC "
        f"{separation_auc(-score, y):.3f}; flagging half the danger points flags {flagged} of "
        f"{int((~y).sum())} safe points"
    )
    ranks = [
        f"{s} {float(np.mean(score < v)):.2f}"
        for s, v in zip(pts.seed[pts.switched], score[pts.switched], strict=True)
    ]
    print("the policy's switch states, share of points scored below them: " + ", ".join(ranks))
    if args.switch_to is not None:
        if not args.journal.is_dir():
            ap.error("--switch-to needs --journal to be the headroom run's folder")
        try:
            _switcher(args, pts, y, names, results)
        except ValueError as err:
            ap.error(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())
