"""The `gss` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import logging
import sys


def build_parser() -> argparse.ArgumentParser:
    # Each subcommand module exposes add_parser(subparsers), which sets `func` on its parser.
    from gss.commands import (
        check_mapping_cmd,
        check_ranking_cmd,
        dataset_cmd,
        emulate_cmd,
        evaluate_cmd,
        generate_cmd,
        headroom_cmd,
        launch_cmd,
        model_cmd,
        node_cmd,
        platform_cmd,
        replay_cmd,
        report_cmd,
        run_cmd,
        train_cmd,
        urdf_cmd,
        verify_cmd,
        view_cmd,
        workspace_cmd,
    )

    parser = argparse.ArgumentParser(
        prog="gss",
        description="Stability training of legged robots on a moving platform (GoRoBoT-II).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    modules = (
        run_cmd,
        urdf_cmd,
        platform_cmd,
        launch_cmd,
        node_cmd,
        emulate_cmd,
        evaluate_cmd,
        verify_cmd,
        generate_cmd,
        train_cmd,
        model_cmd,
        check_mapping_cmd,
        check_ranking_cmd,
        headroom_cmd,
        dataset_cmd,
        view_cmd,
        replay_cmd,
        report_cmd,
        workspace_cmd,
    )
    for module in modules:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        check_seed(args)
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"gss {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        # a path the checks before the work did not foresee: still one line, not a traceback
        print(f"gss {args.command}: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return 2


def check_seed(args: argparse.Namespace) -> None:
    """Every seed feeds numpy's SeedSequence, whose own error for a negative one names no
    option; one check here covers each command's --seed."""
    seed = getattr(args, "seed", None)
    if isinstance(seed, int) and seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {seed}")


if __name__ == "__main__":
    sys.exit(main())
