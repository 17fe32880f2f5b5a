"""The default viewer layout every recording carries (docs/recordings.md): 3D scene, ZMP against the
support zone, platform and flip angles, joint angles against their limits, selected actions."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gss.recording import layout as L

if TYPE_CHECKING:
    import rerun.blueprint as rrb


def default_blueprint() -> rrb.Blueprint:
    import rerun.blueprint as rrb  # lazily: rerun is slow to import

    scene = rrb.Spatial3DView(name="robot on the platform", origin=L.WORLD)
    support = rrb.Spatial2DView(
        name="ZMP vs support zone (top view, forward up)", origin=L.SUPPORT_2D
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(name="platform angles (rad)", origin=L.PLATFORM_ANGLES),
        rrb.TimeSeriesView(name="flip angles (rad)", origin="robot/truth/flip"),
        rrb.TimeSeriesView(
            name="joint angles in their range (0 lower, 1 upper limit)",
            origin=L.JOINT_RANGE,
            axis_y=rrb.ScalarAxis(range=(-0.05, 1.05)),
        ),
        rrb.TimeSeriesView(name="selected actions (index)", origin=L.ACTIVE_ACTIONS),
    )
    raw = rrb.Tabs(
        rrb.TimeSeriesView(name="ZMP margin (m)", origin=f"{L.EPISODE}/support_margin"),
        rrb.TimeSeriesView(name="sensors", origin="robot/sensors"),
        rrb.TimeSeriesView(name="command", origin="robot/command"),
        rrb.TimeSeriesView(name="platform", origin="platform/state"),
        rrb.TimeSeriesView(name="stabilizer", origin="gss/stabilizer"),
        rrb.TimeSeriesView(name="late commands (real time)", origin="robot/late"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, support, raw, row_shares=[3, 2, 2]), plots, column_shares=[3, 2]
        ),
        collapse_panels=False,
    )
