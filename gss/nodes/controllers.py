"""The controllers the stabilizer node runs, behind the node's small `Controller` interface.

The node hands over the sensor message of tick k and the platform state of tick k; the model-
based controllers of gss.control (and the fixed posture) turn them into the command of tick k.
The reference motion is rebuilt from the episode seed exactly as the one-process runner builds
it (gss.episode), so both paths give the same commands.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from gss.control.controllers import CONTROLLER_NAMES, parse_controller
from gss.control.targets import stance_code
from gss.schema import STABILIZER, Message
from gss.timeline import COMMAND_DELAY, CommandPipe


class Controller(Protocol):
    """Turns sensors(k) and platform(k) into the joint command of tick k."""

    stance_code: int  # the stance the next command acts in (gss.control.targets.STANCES)

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode; ``rng`` is the episode's "controller" generator."""

    def command(self, sensors: Message, platform: Message) -> tuple[np.ndarray, np.ndarray]:
        """Joint position targets and velocity feed-forward, 12 values each (rad, rad/s)."""


class ModelBasedController:
    """A gss.control controller (TC1 … FB3, track1..3, fixed, switch, gss) on the episode's motion.

    It also runs the estimator on the sensor messages, exactly as the one-process runner does
    (same stance sequence: the one the plant stepped in, its commands acting `command_delay`
    ticks late), so the learned stabilizer gets x and every tick's transition data (`record`)
    can be published for the recordings.
    """

    def __init__(
        self,
        name: str,
        motion: str = "double",
        seed: int = 0,
        duration: float = 20.0,
        command_delay: int = COMMAND_DELAY,
    ) -> None:
        from gss.control.controllers import make_controller as make
        from gss.control.targets import MotionTargets
        from gss.episode import episode_motion
        from gss.estimation import Estimator

        self.targets = MotionTargets(episode_motion(motion, seed, duration))
        self.inner = make(name, motion=self.targets)
        self.name = name
        self.estimator = Estimator(self.inner.kin)
        self.record = np.zeros(STABILIZER.size)
        self.command_delay = command_delay
        self._reset_stances()
        self._started = False
        self._gated = motion != "double"  # as gss.episode: lift-offs wait for the contact

    @property
    def stance_code(self) -> int:
        return stance_code(self.inner.stance)

    def reset(self, rng: np.random.Generator) -> None:
        self.inner.reset(rng)
        self._reset_stances()
        self._started = False

    def _reset_stances(self) -> None:
        first = self.targets.target(0).stance  # the plant is reset in it
        self._stance = first  # the stance the plant stepped in to reach this tick
        self._stances = CommandPipe(self.command_delay, first)

    def command(self, sensors: Message, platform: Message) -> tuple[np.ndarray, np.ndarray]:
        from robot_io.plant_types import SensorReading

        pose, vel, acc = platform["pose"], platform["vel"], platform["acc"]
        if not self._started:
            self.estimator.reset((pose, vel, acc), self._stance)
            self._started = True
        ft = np.stack([sensors["ft_left"], sensors["ft_right"]])
        reading = SensorReading(
            sensors.tick,
            sensors.sim_time,
            sensors["joint_pos"],
            sensors["gyro"],
            sensors["accel"],
            ft,
        )
        x = self.estimator.update(reading, pose, vel, acc, self._stance)
        target = self.inner.current_target()  # the contact-gated motion tick
        self._stance = self._stances.push(target.stance)  # the stance of the next step
        out = self.inner.command(pose, vel, acc, x, ft[:, 2] if self._gated else None)
        last = self.inner.last
        rec, sl = self.record, STABILIZER.slices
        rec[sl["active"]], rec[sl["level"]] = last.active, last.level
        rec[sl["ddtheta"]], rec[sl["q"]] = last.ddtheta, last.q
        rec[sl["theta_d"]] = target.theta
        rec[sl["stance"]] = stance_code(target.stance)
        rec[sl["x"]] = x
        return out


class FixedPosture:
    """Hold the nominal standing posture whatever happens (a stiff robot; tests subclass it)."""

    def __init__(self) -> None:
        from robot_io.kinematics import RobotKinematics, standing_posture

        self.posture = standing_posture(RobotKinematics.default())
        self.posture.setflags(write=False)
        self.stance_code = 0  # double stance on the left sole
        self._zeros = np.zeros_like(self.posture)
        self._zeros.setflags(write=False)

    def reset(self, rng: np.random.Generator) -> None:
        pass

    def command(self, sensors: Message, platform: Message) -> tuple[np.ndarray, np.ndarray]:
        return self.posture, self._zeros


def controller_names() -> list[str]:
    return [*CONTROLLER_NAMES, "track1", "track2", "track3", "fixed", "switch", "gss", "gss:MODEL"]


def check_controller(name: str) -> None:
    """ValueError naming the valid controllers when `name` is not one."""
    try:
        parse_controller(name)
    except ValueError:
        raise ValueError(
            f"unknown controller {name!r}; valid controllers: {', '.join(controller_names())}"
        ) from None


def make_controller(
    name: str,
    motion: str = "double",
    seed: int = 0,
    duration: float = 20.0,
    command_delay: int = COMMAND_DELAY,
) -> Controller:
    """A new controller by name for one episode's motion."""
    check_controller(name)
    return ModelBasedController(name, motion, seed, duration, command_delay)
