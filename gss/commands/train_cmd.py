"""`gss train`: recordings or datasets → a versioned global self-stabilizer model file."""

from __future__ import annotations

import argparse
import time
import tracemalloc
from pathlib import Path

from tqdm import tqdm

from gss.commands.options import output_file
from gss.data.sources import episode_seeds, load_transitions
from gss.learning.stabilizer import SELECTIONS, check_floor, check_home
from gss.learning.train import TrainConfig, table7, train


def add_parser(sub: argparse._SubParsersAction) -> None:
    d = TrainConfig()
    p = sub.add_parser("train", help="train the global self-stabilizer from recordings/datasets")
    p.add_argument("inputs", nargs="+", type=Path, help="recordings, directories or datasets")
    p.add_argument("--out", type=Path, default=Path("recordings/model.npz"), help="model file")
    p.add_argument("--horizon", type=float, default=d.horizon, help="look-ahead in seconds")
    p.add_argument(
        "--tracking-weight",
        type=float,
        default=d.tracking_weight,
        help="weight of joint tracking against staying up in the reward (1: Eq. 19 as printed)",
    )
    p.add_argument(
        "--features", type=int, default=d.value_features, help="variables per value function (≤ 12)"
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=d.threshold,
        help="affiliation below which a sample starts a new basis",
    )
    p.add_argument(
        "--width",
        type=float,
        default=d.width,
        help="basis width as a fraction of each variable's spread",
    )
    p.add_argument(
        "--map-features",
        type=int,
        default=d.map_features,
        help="joint angles per joint-mapping network (1 fitted the analytic rows best here)",
    )
    p.add_argument("--omega", type=float, default=d.omega, help="ω_C of Eq. 16")
    p.add_argument(
        "--max-bases",
        type=int,
        default=d.max_bases,
        help="bases per value function (bounds the stabilizer's tick)",
    )
    p.add_argument(
        "--no-options",
        dest="options",
        action="store_false",
        help="train no controller (option) values (selection=options then refuses the model)",
    )
    p.add_argument(
        "--option-horizon",
        type=float,
        default=d.option_horizon,
        help="look-ahead of the controller values in seconds",
    )
    p.add_argument(
        "--option-features",
        type=int,
        default=d.option_features,
        help="variables per controller value (≤ 12)",
    )
    p.add_argument(
        "--option-groups",
        default=",".join(d.option_groups),
        help="variable groups the controller values choose from (e.g. platform,dplatform,torso)",
    )
    p.add_argument(
        "--option-width",
        type=float,
        default=d.option_width,
        help="controller-value basis width as a fraction of each variable's spread",
    )
    p.add_argument("--seed", type=int, default=d.seed)
    add_run_defaults(p)
    p.set_defaults(func=_run)


RUN_DEFAULTS = ("selection", "home", "floor")  # what a model file says about how it runs


def add_run_defaults(p: argparse.ArgumentParser) -> None:
    """--selection, --home and --floor: how the stabilizer runs on a model by default."""
    run = p.add_argument_group(
        "how the stabilizer runs on this model by default (`gss?…` options override them)"
    )
    run.add_argument("--selection", choices=SELECTIONS, help="controllers, options, …")
    run.add_argument(
        "--home",
        help="home controller, e.g. TC1, or per motion and impacts, e.g. "
        "single+impacts:FC2/TC1 (none: off)",
    )
    run.add_argument("--floor", type=float, help="floor as a fraction of the standing return")


def run_defaults(args: argparse.Namespace, has_options: bool = True) -> dict:
    """The model's run-time defaults from the command line, checked before any training."""
    defaults: dict = {}
    if args.selection is not None:
        if args.selection == "options" and not has_options:
            raise ValueError(
                "--selection options needs the controller values (train without --no-options)"
            )
        defaults["selection"] = args.selection
    if args.home is not None:
        check_home(args.home)
        defaults["home"] = args.home
    if args.floor is not None:
        defaults["floor"] = check_floor(args.floor, "--floor")
    return defaults


def _run(args: argparse.Namespace) -> int:
    output_file(args.out)  # before the data is read and the model trained
    cfg = TrainConfig(
        horizon=args.horizon,
        tracking_weight=args.tracking_weight,
        value_features=args.features,
        map_features=args.map_features,
        threshold=args.threshold,
        width=args.width,
        omega=args.omega,
        max_bases=args.max_bases,
        options=args.options,
        option_horizon=args.option_horizon,
        option_features=args.option_features,
        option_groups=tuple(filter(None, args.option_groups.split(","))),
        option_width=args.option_width,
        seed=args.seed,
    )
    cfg.validate()
    defaults = run_defaults(args, args.options)
    tracemalloc.start()
    t0 = time.perf_counter()
    tr = load_transitions(args.inputs)
    t1 = time.perf_counter()
    print(f"{len(tr)} transitions from {tr.n_episodes} episodes ({t1 - t0:.1f} s to load)")
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage) or bars.setdefault(stage, tqdm(total=total, desc=stage, unit="fn"))
        bar.n = done
        bar.refresh()

    model = train(tr, cfg, progress)
    for bar in bars.values():
        bar.close()
    t2 = time.perf_counter()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    model.meta["source"] = [str(p) for p in args.inputs]
    model.meta["training_seeds"] = episode_seeds(args.inputs)  # `gss verify` avoids them
    model.meta.update(defaults)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print(table7(model))
    actions = len({int(j) for j in model.pairs[:, 0]})
    print(
        f"{len(model.pairs)} value functions (one per action and formula level, over the "
        f"{actions} actions above), {model.meta['converged']} of them converged"
    )
    if model.options is not None:
        sizes = dict(zip(model.meta["option_features"], model.options.bank.sizes, strict=True))
        print(f"controller values ({cfg.option_horizon:g} s ahead; selection=options):")
        for name, feats in model.meta["option_features"].items():
            print(f"  {name:<4} {', '.join(feats)}  | {sizes[name]} bases")
    if defaults:
        shown = "&".join(f"{k}={v}" for k, v in defaults.items())
        print(f"runs as gss:{args.out}?{shown} unless told otherwise")
    print(f"trained in {t2 - t1:.1f} s, peak memory {peak / 2**20:.0f} MiB; wrote {args.out}")
    return 0
