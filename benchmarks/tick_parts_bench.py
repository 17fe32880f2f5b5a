"""A controller tick's arithmetic parts, on the inputs of a real episode, against another checkout.

Run: python benchmarks/tick_parts_bench.py [--against OTHER_CHECKOUT] [--controller TC1]
     [--motion single] [--preset sim-tilt] [--duration 4]

One in-process episode records every call of the task model (`TaskModel.update`), the adjustment
formulas (`adjustments`) and the control law (`solve`); each part is then timed on exactly those
inputs, call after call. With `--against`, the same three functions loaded from another
checkout's source (say a `git worktree` of the commit before a change) are timed on the same
inputs, alternately with this checkout's, in the same process: a per-part ratio that a busy
machine's slow spells hit on both sides. Reported: the best of `--repeats` passes, µs per call
(the best pass is the one least disturbed by the host). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np

import gss.control.controllers as controllers
from gss.control import adjustments as adjustments_mod
from gss.control import control_law, task_model
from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec

PARTS = {  # part → (module path inside a checkout, this checkout's module)
    "task model": ("gss/control/task_model.py", task_model),
    "adjustments": ("gss/control/adjustments.py", adjustments_mod),
    "control law": ("gss/control/control_law.py", control_law),
}


def _load(name: str, path: Path) -> ModuleType:
    """A module from another checkout's file, under its own name (its imports resolve here)."""
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def record_calls(spec: EpisodeSpec) -> dict[str, list[tuple]]:
    """The arguments of every call of the three parts during one episode."""
    calls: dict[str, list[tuple]] = {k: [] for k in PARTS}
    update, adjust, solve = task_model.TaskModel.update, controllers.adjustments, controllers.solve

    def rec_update(self, *a):
        calls["task model"].append((self, *a))
        return update(self, *a)

    def rec_adjust(*a):
        calls["adjustments"].append(a)
        return adjust(*a)

    def rec_solve(*a):
        calls["control law"].append(a)
        return solve(*a)

    task_model.TaskModel.update = rec_update
    controllers.adjustments, controllers.solve = rec_adjust, rec_solve
    try:
        run_episode(spec)
    finally:
        task_model.TaskModel.update = update
        controllers.adjustments, controllers.solve = adjust, solve
    return calls


def _functions(mod_tm: ModuleType, mod_adj: ModuleType, mod_cl: ModuleType) -> dict:
    return {
        "task model": mod_tm.TaskModel.update,
        "adjustments": mod_adj.adjustments,
        "control law": mod_cl.solve,
    }


def _pass(fn, calls: list[tuple]) -> float:
    t = time.perf_counter()
    for c in calls:
        fn(*c)
    return (time.perf_counter() - t) / len(calls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--against", default=None, help="another checkout's root to compare with")
    ap.add_argument("--controller", default="TC1")
    ap.add_argument("--motion", default="single")
    ap.add_argument("--preset", default="sim-tilt")
    ap.add_argument("--seed", type=int, default=1001)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    spec = EpisodeSpec(
        args.preset, args.seed, args.duration, controller=args.controller, motion=args.motion
    )
    calls = record_calls(spec)
    here = _functions(task_model, adjustments_mod, control_law)
    sides = {"this checkout": (here, calls)}
    if args.against:
        root = Path(args.against)
        mods = [_load(f"_other_{i}", root / rel) for i, (rel, _) in enumerate(PARTS.values())]
        other = _functions(*mods)
        # the other task model needs its own instance (its own pinocchio data and templates)
        kin = calls["task model"][0][0].kin
        twin = mods[0].TaskModel(kin)
        other_calls = dict(calls)
        other_calls["task model"] = [(twin, *c[1:]) for c in calls["task model"]]
        sides = {"against": (other, other_calls), "this checkout": (here, calls)}
    print(
        f"{args.controller} {args.motion} on {args.preset}, seed {args.seed}, "
        f"{args.duration:g} s: {len(calls['task model'])} ticks"
    )
    best = {label: {k: np.inf for k in PARTS} for label in sides}
    for _ in range(args.repeats):  # alternately: a slow spell hits both sides
        for label, (fns, cs) in sides.items():
            for k in PARTS:
                best[label][k] = min(best[label][k], _pass(fns[k], cs[k]))
    labels = list(sides)
    head = "".join(f"{lb:>16s}" for lb in labels)
    print(f"{'µs per call':14s}{head}" + ("   ratio" if args.against else ""))
    rows = {k: [best[lb][k] * 1e6 for lb in labels] for k in PARTS}
    rows["sum"] = [sum(best[lb].values()) * 1e6 for lb in labels]
    for k, vals in rows.items():
        ratio = f"   {vals[-1] / vals[0]:5.2f}" if args.against else ""
        print(f"  {k:12s}" + "".join(f"{v:16.1f}" for v in vals) + ratio)


if __name__ == "__main__":
    main()
