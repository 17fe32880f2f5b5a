"""Reference motions: leg IK, LIPM pattern, swing feet (docs/design.md#reference-motions)."""

from gss.motions.leg_ik import (
    IKError,
    LegGeometry,
    LegSolution,
    solve_leg,
    torso_pose_for_com,
    whole_body_ik,
    whole_body_rates,
)
from gss.motions.lipm import CoMTrajectory, PreviewGains, preview_control, preview_gains
from gss.motions.reference import (
    DOUBLE,
    LEFT,
    RIGHT,
    STANCE,
    DoubleStance,
    Footstep,
    MotionArrays,
    MotionSample,
    ReferenceMotion,
    SingleStance,
    Stepping,
    SteppingConfig,
    make_motion,
    nominal_stance,
)
from gss.motions.swing import SwingTrajectory

__all__ = [
    "DOUBLE",
    "LEFT",
    "RIGHT",
    "STANCE",
    "CoMTrajectory",
    "DoubleStance",
    "Footstep",
    "IKError",
    "LegGeometry",
    "LegSolution",
    "MotionArrays",
    "MotionSample",
    "PreviewGains",
    "ReferenceMotion",
    "SingleStance",
    "Stepping",
    "SteppingConfig",
    "SwingTrajectory",
    "make_motion",
    "nominal_stance",
    "preview_control",
    "preview_gains",
    "solve_leg",
    "torso_pose_for_com",
    "whole_body_ik",
    "whole_body_rates",
]
