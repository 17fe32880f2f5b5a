"""Each report figure as a small rerun recording: the PNG, its caption and the plotted data.

A figure drawn from many episodes has no single recording to open; its view file holds the
very numbers the figure plotted (Scalars over `sim_time`, Points2D, LineStrips2D, bar charts,
tensors) with a blueprint of its own, so `gss view` / `rerun` open it ready to read.
The 2D views negate y: rerun draws image coordinates (y down), the figures draw y up.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gss.recording import layout as L
from gss.report.common import FigureResult

TIMELINE = L.SIM_TIME
MAX_POINTS = 20_000
GREEN, RED = (42, 157, 58), (208, 48, 48)


def write_view(fig: FigureResult, path: Path, text: str = "") -> Path:
    """Write `path` (.rrd) for `fig`; `text` is extra Markdown for the caption panel."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(L.APP_ID, recording_id=f"report-{fig.name}-{uuid.uuid4().hex[:8]}")
    rec.set_sinks(rr.FileSink(str(path)))
    try:
        rec.send_recording_name(f"report: {fig.title}")
        rec.log("figure/png", rr.EncodedImage(path=fig.png), static=True)
        src = "\n".join(f"- {e.label}" for e in fig.episodes[:50])
        doc = f"# {fig.title}\n\n{fig.caption}\n\n{text}\n\n" + (
            f"Episodes:\n\n{src}" if src else ""
        )
        rec.log(
            "figure/caption", rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True
        )
        views = WRITERS[fig.kind](rec, fig.data) or [
            rrb.TextDocumentView(name="(no data)", origin="figure/caption")
        ]
        rec.send_blueprint(
            rrb.Blueprint(
                rrb.Horizontal(
                    rrb.Vertical(
                        rrb.Spatial2DView(name="figure", origin="figure/png"),
                        rrb.TextDocumentView(name="caption", origin="figure/caption"),
                        row_shares=[3, 1],
                    ),
                    rrb.Grid(*views) if len(views) > 1 else views[0],
                ),
                collapse_panels=True,
            )
        )
    finally:
        rec.flush()
        rec.disconnect()
    fig.view = path
    return path


def _series(rec, entity: str, t: np.ndarray, values: np.ndarray, name: str, points=False) -> None:
    kind = rr.SeriesPoints(names=[name]) if points else rr.SeriesLines(names=[name])
    rec.log(entity, kind, static=True)
    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t, np.float64))],
        columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)),
    )


def _zmp(rec, data) -> list:
    views = []
    for i, p in enumerate(data["panels"]):
        for c, axis in enumerate("xy"):
            root = f"zmp/{i}/{axis}"
            views.append(rrb.TimeSeriesView(name=f"{i}: ZMP {axis} (mm)", origin=root))
            _series(rec, f"{root}/zmp", p["t"], 1e3 * p["zmp"][:, c], f"ZMP {axis}")
            _series(rec, f"{root}/zone_min", p["t"], 1e3 * p["extent"][:, 2 * c], "zone min")
            _series(rec, f"{root}/zone_max", p["t"], 1e3 * p["extent"][:, 2 * c + 1], "zone max")
    return views


def _joints(rec, data) -> list:
    views = []
    for j, name in enumerate(data["names"]):
        views.append(rrb.TimeSeriesView(name=f"{name} (°)", origin=f"joints/{name}"))
        t = data["t"]
        _series(rec, f"joints/{name}/angle", t, np.degrees(data["joint_pos"][:, j]), name)
        for lim in ("lower", "upper"):
            const = np.full(len(t), np.degrees(data[lim][j]))
            _series(rec, f"joints/{name}/{lim}", t, const, f"{lim} limit")
    return views


def _actions(rec, data) -> list:
    views = []
    for i, p in enumerate(data["panels"]):
        views.append(rrb.TimeSeriesView(name=f"{i}: {p['episode']}", origin=f"actions/{i}"))
        for k, name in enumerate(p["actions"]):
            lvl = p["level"][:, k]
            row = np.where(lvl > 0, -float(k), np.nan)  # one row per action, like the raster
            _series(rec, f"actions/{i}/{name}", p["t"], row, name, points=True)
            _series(rec, f"levels/{i}/{name}", p["t"], lvl, f"{name} level")
    return views


def _points(rec, entity, xy, ok, radius):
    step = max(1, -(-len(xy) // MAX_POINTS))  # every step-th sample: a bounded view file
    xy, ok = xy[::step], ok[::step]
    colours = np.where(ok[:, None], GREEN, RED).astype(np.uint8)
    rec.log(entity, rr.Points2D(xy * [1, -1], colors=colours, radii=radius), static=True)


def _success_map(rec, data) -> list:
    views = [
        rrb.Spatial2DView(name="success rate over ZMP (mm)", origin="map/zmp"),
        rrb.Spatial2DView(name="success rate over flip (°)", origin="map/flip"),
    ]
    for key, scale, radius in (("zmp", 1e3, 0.3), ("flip", np.degrees(1.0), 0.05)):
        m = data[f"{key}_map"]
        pts = data[key]
        use = np.all(np.isfinite(pts), axis=1)
        _points(rec, f"map/{key}/samples", scale * pts[use], data["survives"][use], radius)
        for lv, segs in m["contours"].items():
            strips = [scale * s * [1, -1] for s in segs if len(s) > 1]
            if strips:
                width = 3 * radius if lv == 0.8 else radius
                rec.log(
                    f"map/{key}/contour_{round(100 * lv)}",
                    rr.LineStrips2D(strips, radii=width, labels=[f"{100 * lv:.0f}%"]),
                    static=True,
                )
    x0, x1, y0, y1 = 1e3 * data["zone"]
    if np.all(np.isfinite([x0, x1, y0, y1])):
        box = np.array([[x0, -y0], [x1, -y0], [x1, -y1], [x0, -y1], [x0, -y0]])
        rec.log(
            "map/zmp/support",
            rr.LineStrips2D([box], radii=0.6, labels=["support zone"]),
            static=True,
        )
    return views


def _phase(rec, data) -> list:
    views = []
    for motion, p in data["panels"].items():
        for axis, ang, rate in (
            ("roll", "theta_p1", "dtheta_p1"),
            ("pitch", "theta_p2", "dtheta_p2"),
        ):
            views.append(
                rrb.Spatial2DView(name=f"{motion} {axis} (°, °/s)", origin=f"phase/{motion}/{axis}")
            )
            if len(p[ang]):
                xy = np.degrees(np.c_[p[ang], p[rate]])
                _points(rec, f"phase/{motion}/{axis}", xy, p["stable"], 0.3)
    return views


def _table8(rec, data) -> list:
    groups = list(dict.fromkeys((b["preset"], b["motion"], b["impact"]) for b in data["bars"]))
    views = [
        rrb.BarChartView(name=f"{m} {i} ({p})", origin=f"table8/{p}/{m}/{i}") for p, m, i in groups
    ]
    for p, m, i in groups:
        rates = [
            b["rate"] for b in data["bars"] if (b["preset"], b["motion"], b["impact"]) == (p, m, i)
        ]
        rec.log(f"table8/{p}/{m}/{i}", rr.BarChart(np.asarray(rates)), static=True)
    return views


def _falls(rec, data) -> list:
    views = []
    for kind in ("phases", "saturations"):
        for label, counts in zip(data["cells"], data[kind], strict=True):
            entity = f"falls/{kind}/{label}"
            rec.log(entity, rr.BarChart(np.asarray(counts, np.float64)), static=True)
            views.append(rrb.BarChartView(name=f"{label}: {kind}", origin=entity))
    return views


def _features(rec, data) -> list:
    rec.log(
        "features/matrix",
        rr.Tensor(np.asarray(data["matrix"], np.uint8), dim_names=["function", "variable"]),
        static=True,
    )
    return [rrb.TensorView(name="functions × variables", origin="features/matrix")]


WRITERS: dict[str, Callable] = {
    "zmp": _zmp,
    "joints": _joints,
    "actions": _actions,
    "success_map": _success_map,
    "phase": _phase,
    "table8": _table8,
    "falls": _falls,
    "features": _features,
}
