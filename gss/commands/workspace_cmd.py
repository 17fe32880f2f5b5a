"""`gss workspace`: the joint margins of the balanced standing postures over a tilt range."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gss.commands.options import FIGURE_SUFFIXES, output_file
from gss.control.gains import gains
from gss.motions.reachability import STANCES, Reach, balanced_posture_reach, tilt_grid
from robot_io.robot_model import JOINT_NAMES


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "workspace",
        help="joint margins of the balanced postures over the platform's tilt range (a figure)",
    )
    p.add_argument("--tilt", type=float, default=25.0, help="tilt amplitude per axis, degrees")
    p.add_argument("--steps", type=int, default=21, help="grid points per axis")
    p.add_argument("--out", type=Path, default=Path("workspace.png"), help="figure to write")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if not (0 < args.tilt < 60 and args.steps >= 2):
        raise ValueError("--tilt must be in (0, 60) degrees and --steps at least 2")
    output_file(args.out, suffixes=FIGURE_SUFFIXES)  # matplotlib picks the format by the name
    amp = np.deg2rad(args.tilt)
    grid = tilt_grid(amp, args.steps)
    reach = {s: balanced_posture_reach(grid, s) for s in STANCES}
    eps = np.degrees(max(gains(level).eps_joint[0] for level in (1, 2, 3)))
    disc = np.hypot(grid[:, 0], grid[:, 1]) <= amp + 1e-9
    for stance, r in reach.items():
        worst = np.degrees(r.margin[disc].min(axis=0))
        i = int(np.argmin(worst))
        print(
            f"{stance:9s} smallest margin within {args.tilt:g}° of tilt: "
            f"{worst[i]:.1f}° ({JOINT_NAMES[i]}); ε = {eps:g}°"
        )
    plot(reach, disc, eps, args.tilt, args.out)
    print(f"wrote {args.out}")
    return 0


def plot(reach: dict[str, Reach], disc: np.ndarray, eps: float, tilt: float, out: Path) -> None:
    """Per stance: each joint's smallest margin (bars, against ε) and the map of the smallest
    margin of any joint over the tilt grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(reach), 2, figsize=(12, 4 * len(reach)))
    for row, (stance, r) in zip(axes, reach.items(), strict=True):
        worst = np.degrees(r.margin[disc].min(axis=0))
        row[0].bar(range(12), worst, color=["C3" if w < eps else "C0" for w in worst])
        row[0].axhline(eps, color="k", ls="--", label=f"ε = {eps:g}°")
        row[0].set_xticks(range(12), JOINT_NAMES, rotation=60, fontsize=8)
        row[0].set_ylabel("smallest margin to a limit (°)")
        row[0].set_title(f"{stance} stance, tilt within {tilt:g}°")
        row[0].legend()
        n = int(round(np.sqrt(len(r.tilt))))
        worst_any = np.degrees(r.margin.min(axis=1)).reshape(n, n)
        ext = np.degrees(
            [r.tilt[:, 1].min(), r.tilt[:, 1].max(), r.tilt[:, 0].min(), r.tilt[:, 0].max()]
        )
        im = row[1].imshow(worst_any, origin="lower", extent=ext, cmap="RdYlGn", vmin=0, vmax=40)
        row[1].contour(
            np.linspace(ext[0], ext[1], n),
            np.linspace(ext[2], ext[3], n),
            worst_any,
            [eps],
            colors="k",
        )
        row[1].set_xlabel("platform pitch (°)")
        row[1].set_ylabel("platform roll (°)")
        row[1].set_title(f"{stance}: smallest margin of any joint (°), ε contour")
        fig.colorbar(im, ax=row[1])
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
