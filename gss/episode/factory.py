"""Controllers by name: the 18 of Table 5, the tracking selection, the stiff posture, random
switching and the learned stabilizer. The one place that knows every kind, above both
gss.control and gss.learning, so neither needs the other's."""

from __future__ import annotations

from gss.catalog import FIXED, LEARNED, REGIME, SWITCH, parse_controller
from gss.control.controllers import BalanceController, FixedPosture
from gss.control.regime_switch import RegimeController, parse_regime
from gss.control.switching import SwitchingController, parse_switch
from gss.control.targets import MotionTargets, motion_targets
from gss.learning.stabilizer import GlobalStabilizer, check_learned, parse_learned
from robot_io.kinematics import RobotKinematics

Controller = BalanceController | FixedPosture


def check_controller_ready(name: str) -> None:
    """Parse every option and read any model file the controller names, so a bad name fails at
    once (ValueError, FileNotFoundError) rather than inside an episode or a node process."""
    family, _ = parse_controller(name)
    if family == SWITCH:
        parse_switch(name)
    elif family == REGIME:
        parse_regime(name)
    elif family == LEARNED:
        check_learned(name)


def make_controller(
    name: str, kin: RobotKinematics | None = None, motion: MotionTargets | None = None
) -> Controller:
    """A controller by name: TC1 … FB3, track1..3, fixed, switch, regime, gss or gss:MODEL.npz."""
    family, _ = parse_controller(name)
    if family == FIXED:
        return FixedPosture(kin, motion)
    motion = motion or motion_targets("double")
    if family == SWITCH:
        return SwitchingController(motion.motion.name, kin, motion, **parse_switch(name))
    if family == REGIME:
        return RegimeController(parse_regime(name), kin, motion)
    if family == LEARNED:
        path, options = parse_learned(name)
        return GlobalStabilizer(path, kin, motion, **options)
    return BalanceController(name, kin, motion)
