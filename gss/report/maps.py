"""Figures over states of many episodes: the success-rate map over ZMP and flip angle (Fig. 15)
and stable/unstable windows in the platform's phase space (Fig. 18).

The success rate at a grid point is the Gaussian-kernel weighted mean of the samples' labels
(survives the next 3 s or not). The kernel is separable, so the sums over samples are two
matrix products per chunk of samples: exact, vectorised and bounded in memory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gss.report.common import FigureResult, new_figure, save
from gss.report.rundir import EpisodeRef
from gss.studies.traces import Trace, map_samples, survives

Pair = tuple[EpisodeRef, Trace]
LEVELS = (0.2, 0.4, 0.6, 0.8, 0.95)
SIGMA_ZMP = 0.005  # m (the paper's 5 mm)
SIGMA_FLIP = math.radians(0.5)
HORIZON = 3.0  # s
STABLE, UNSTABLE = "#2a9d3a", "#d03030"


def success_rate_map(
    points: np.ndarray,
    labels: np.ndarray,
    sigma: float,
    gx: np.ndarray,
    gy: np.ndarray,
    min_weight: float = 1.0,
    chunk: int = 20_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Kernel-weighted success rate (ny, nx) on the grid and the kernel weight behind it.

    Grid points with less than `min_weight` (about one sample's worth) are NaN: no data.
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    y = np.asarray(labels, np.float64).ravel()
    num = np.zeros((len(gy), len(gx)))
    den = np.zeros((len(gy), len(gx)))
    for s in range(0, len(points), chunk):  # chunks of samples, each one BLAS product
        p = points[s : s + chunk]
        ax = np.exp(-0.5 * ((p[:, :1] - gx[None, :]) / sigma) ** 2)
        ay = np.exp(-0.5 * ((p[:, 1:] - gy[None, :]) / sigma) ** 2)
        den += ay.T @ ax
        num += (ay * y[s : s + chunk, None]).T @ ax
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(den >= min_weight, num / den, np.nan)
    return rate, den


def axis_grid(
    values: np.ndarray, sigma: float, keep: Sequence[float] = (), n_max: int = 120
) -> np.ndarray:
    """Grid over the bulk of the samples (0.5–99.5 percentile) and `keep`, padded by 3σ."""
    lo, hi = np.percentile(values, [0.5, 99.5]) if len(values) else (0.0, 0.0)
    lo, hi = min([lo, *keep]) - 3 * sigma, max([hi, *keep]) + 3 * sigma
    step = max(sigma / 2, (hi - lo) / n_max)
    return np.arange(lo, hi + step / 2, step)


def _contours(ax, gx, gy, rate, scale):
    if not np.any(np.isfinite(rate)) or np.nanmax(rate) == np.nanmin(rate):
        return {lv: [] for lv in LEVELS}
    cs = ax.contour(
        scale * gx,
        scale * gy,
        rate,
        levels=list(LEVELS),
        cmap="viridis",
        linewidths=[2.5 if lv == 0.8 else 1.0 for lv in LEVELS],
    )
    ax.clabel(cs, fmt=lambda v: f"{100 * v:.0f}%", fontsize=7)
    return {
        lv: [seg / scale for seg in segs] for lv, segs in zip(cs.levels, cs.allsegs, strict=True)
    }


def success_map_figure(
    episodes: Sequence[Pair],
    out_dir: Path,
    source: str,
    name: str = "success_map",
    horizon: float = HORIZON,
    sigma_zmp: float = SIGMA_ZMP,
    sigma_flip: float = SIGMA_FLIP,
) -> FigureResult:
    """(a) success rate over (ZMP x, y), support zone drawn; (b) over (θ_S1, θ_S2) in degrees."""
    trs = [tr for _, tr in episodes]
    use_ = [map_samples(t, horizon) for t in trs]  # known outcome, the motion's own stance
    zmp = (
        np.concatenate([t.zmp_support[u] for t, u in zip(trs, use_, strict=True)]).astype(
            np.float64
        )
        if trs
        else np.zeros((0, 2))
    )
    pairs = list(zip(trs, use_, strict=True))
    flip = (
        np.concatenate([t.flip[u] for t, u in pairs]).astype(np.float64)
        if trs
        else np.zeros((0, 2))
    )
    ok = np.concatenate([survives(t, horizon)[u] for t, u in pairs]) if trs else np.zeros(0, bool)
    extent = np.concatenate([t.support_extent[u] for t, u in pairs]) if trs else np.zeros((0, 4))
    finite = np.all(np.isfinite(extent), axis=1)
    zone = np.median(extent[finite], axis=0) if finite.any() else np.full(4, np.nan)
    data: dict = {"zmp": zmp, "flip": flip, "survives": ok, "zone": zone, "horizon": horizon}
    dropped = {}
    fig = new_figure(13, 5.6)
    ax_z, ax_f = fig.subplots(1, 2)
    for key, ax, pts, sigma, scale in (
        ("zmp", ax_z, zmp, sigma_zmp, 1e3),
        ("flip", ax_f, flip, sigma_flip, math.degrees(1.0)),
    ):
        use = np.all(np.isfinite(pts), axis=1)  # no ZMP without contact force
        dropped[key] = int(np.count_nonzero(~use))
        pts, lab = pts[use], ok[use]
        keep = zone.tolist() if key == "zmp" and np.all(np.isfinite(zone)) else [0.0]
        gx = axis_grid(pts[:, 0], sigma, keep[:2])
        gy = axis_grid(pts[:, 1], sigma, keep[2:] or keep)
        rate, weight = success_rate_map(pts, lab, sigma, gx, gy)
        if np.any(np.isfinite(rate)):
            im = ax.pcolormesh(
                scale * gx, scale * gy, rate, cmap="RdYlGn", vmin=0, vmax=1, shading="nearest"
            )
            fig.colorbar(im, ax=ax, label="success rate")
        lines = _contours(ax, gx, gy, rate, scale)
        cell = (gx[1] - gx[0]) * (gy[1] - gy[0]) if len(gx) > 1 and len(gy) > 1 else 0.0
        area80 = float(np.count_nonzero(rate >= 0.8)) * cell
        data[key + "_map"] = {
            "gx": gx,
            "gy": gy,
            "rate": rate,
            "weight": weight,
            "contours": lines,
            "sigma": sigma,
            "area80": area80,
            "dropped": dropped[key],
        }
        ax.set_aspect("equal" if key == "zmp" else "auto")
    x0, x1, y0, y1 = 1e3 * zone
    ax_z.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="k", lw=1.5, label="support zone")
    ax_z.legend(fontsize=7, loc="upper right")
    ax_z.set(xlabel="ZMP x (mm)", ylabel="ZMP y (mm)", title="(a) over the ZMP about O_S")
    ax_f.set(xlabel="θ_S1 roll flip (°)", ylabel="θ_S2 pitch flip (°)", title="(b) over the flip")
    zone_area = (zone[1] - zone[0]) * (zone[3] - zone[2])
    data["area80_ratio"] = data["zmp_map"]["area80"] / zone_area if zone_area > 0 else math.nan
    title = f"Success rate of recovering within {horizon:g} s"
    fig.suptitle(f"{title} — {source}", fontsize=10)
    png, size = save(fig, out_dir, name)
    ratio = data["area80_ratio"]
    caption = (
        f"{source}: {len(ok)} samples of {len(trs)} episodes, each labelled by whether the "
        f"episode survives the next {horizon:g} s; Gaussian kernel σ = {1e3 * sigma_zmp:g} mm "
        f"(ZMP) and {math.degrees(sigma_flip):g}° (flip); thick contour: 80%; black: the support "
        "zone (median extent). Blank: too few samples (kernel weight < 1)."
        + (
            f" The area where the rate is ≥ 80% is {ratio:.2f} × the support zone's."
            if math.isfinite(ratio)
            else ""
        )
        + (
            f" Samples without a finite value left out: {dropped['zmp']} (ZMP), "
            f"{dropped['flip']} (flip)."
            if any(dropped.values())
            else ""
        )
    )
    return FigureResult(
        "success_map", name, title, caption, png, size, data, [r for r, _ in episodes]
    )


def phase_figure(
    windows: Sequence[dict], out_dir: Path, source: str, name: str = "phase"
) -> FigureResult:
    """Per motion: platform roll (θ_P1, θ̇_P1) and pitch (θ_P2, θ̇_P2) at each window's end."""
    motions = list(dict.fromkeys(w["motion"] for w in windows)) or ["(none)"]
    fig = new_figure(4.2 * len(motions) + 0.8, 7.5)
    axes = fig.subplots(2, len(motions), squeeze=False)
    panels = {}
    for col, motion in enumerate(motions):
        mine = [w for w in windows if w["motion"] == motion]
        arr = {
            k: np.array([w[k] for w in mine], dtype=float)
            for k in ("theta_p1", "theta_p2", "dtheta_p1", "dtheta_p2")
        }
        stable = np.array([bool(w["stable"]) for w in mine], dtype=bool)
        panels[motion] = {**arr, "stable": stable}
        for row, (ang, rate, axis) in enumerate(
            (("theta_p1", "dtheta_p1", "roll θ_P1"), ("theta_p2", "dtheta_p2", "pitch θ_P2"))
        ):
            ax = axes[row, col]
            for mask, colour, marker, lab in (
                (stable, STABLE, "o", "stable"),
                (~stable, UNSTABLE, "x", "unstable"),
            ):
                ax.scatter(
                    np.degrees(arr[ang][mask]),
                    np.degrees(arr[rate][mask]),
                    s=12,
                    c=colour,
                    marker=marker,
                    label=f"{lab} ({mask.sum()})",
                    lw=1,
                )
            ax.set(xlabel=f"{axis} (°)", ylabel=f"{axis} rate (°/s)")
            ax.set_title(f"{motion}: {axis}", fontsize=9)
            ax.legend(fontsize=7)
    title = "Stability windows in the platform's phase space"
    fig.suptitle(f"{title} — {source}", fontsize=10)
    png, size = save(fig, out_dir, name)
    caption = (
        f"{source}. Each point is a stability window: the platform state at its end (stable: "
        "no fall within it) or at the fall (unstable); top: roll, bottom: pitch."
    )
    return FigureResult("phase", name, title, caption, png, size, {"panels": panels})
