"""`gss model`: show a model file's run-time defaults, or write a copy with other ones.

A model carries how the stabilizer runs on it by default (selection, home, floor; `gss train
--selection/--home/--floor`). Choosing them is a measurement on held-out seeds, not a training
step, so they can be changed without retraining (docs/design.md#home-per-cell): the copy's
arrays are the original's, its header the original's but for the defaults given.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gss.commands.options import output_file
from gss.commands.train_cmd import RUN_DEFAULTS, add_run_defaults, run_defaults
from gss.learning.model import GssModel


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="show a model's run-time defaults, or copy it with others")
    p.add_argument("model", nargs="?", type=Path, help="model file (default: the embedded one)")
    p.add_argument("--out", type=Path, help="write a copy with the defaults given here")
    add_run_defaults(p)
    p.set_defaults(func=_run)


def describe(model: GssModel) -> str:
    """One line: the defaults the model runs with and how much it was trained on."""
    meta = model.meta
    shown = "&".join(f"{k}={meta[k]}" for k in RUN_DEFAULTS if k in meta) or "(none)"
    seeds = meta.get("training_seeds") or []
    return f"runs as gss?{shown}; trained on {len(seeds)} seeds, {len(model.pairs)} value functions"


def _run(args: argparse.Namespace) -> int:
    model = GssModel.load(args.model)
    print(f"{args.model or 'embedded model'}: {describe(model)}")
    defaults = run_defaults(args, model.options is not None)
    if not defaults:
        if args.out is not None:
            raise ValueError("--out needs a default to change (--selection, --home or --floor)")
        return 0
    if args.out is None:
        raise ValueError("give --out for the copy with the new defaults (a model is not changed)")
    if args.out.exists():
        raise ValueError(f"{args.out} exists; choose a new file for the copy")
    model.meta.update(defaults)
    output_file(args.out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print(f"{args.out}: {describe(GssModel.load(args.out))}")
    return 0
