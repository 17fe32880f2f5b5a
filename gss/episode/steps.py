"""The two halves of one control tick, the same in one process and over a bus.

`StabilizerStep` is the robot's computer: sensors(k) and platform(k) in, through the estimator
and the controller, command(k) out with what the tick leaves for the recordings. `PlantStep` is
the plant's side: the command that has reached the servos, the stance switch a lift-off or
touchdown asks for, and the physics step k → k+1. gss.episode.run chains them in a loop; the
stabilizer and plant nodes call them on the messages they receive (docs/design.md#one-tick).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from gss.catalog import CONTROL_DT
from gss.control.adjustments import Target
from gss.control.controllers import TickRecord
from gss.control.targets import MotionTargets
from gss.episode.factory import make_controller
from gss.episode.spec import EpisodeSpec, episode_motion
from gss.estimation import Estimator
from gss.timeline import CommandPipe
from robot_io.kinematics import RobotKinematics
from robot_io.plant_types import SensorReading
from robot_io.plants import Plant

# (joint positions, velocity feed-forward or None, stance): what reaches the servos
Command = tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]


@dataclass
class StepOutput:
    """What one stabilizer tick produced: the command and the transition data of the tick."""

    pos: np.ndarray  # (12,) joint position command, rad
    vel: np.ndarray  # (12,) velocity feed-forward, rad/s
    stance: tuple[str, ...]  # the stance the command acts in (the contact-gated motion tick's)
    theta_d: np.ndarray  # (12,) the motion's posture at that tick, for the reward
    x: np.ndarray | None  # the estimated system variables, None without the estimator
    last: TickRecord  # the controller's actions, levels, θ̈ and q of the tick

    @property
    def command(self) -> Command:
        return self.pos, self.vel, self.stance


class StabilizerStep:
    """The estimator and the controller of one episode, ticked on sensors and platform state.

    The reference motion is rebuilt from the episode's seed, so every runner gets the same plan.
    The estimator runs when x is wanted (`estimate`) and whenever the motion's lift-offs and
    touchdowns are gated on it (every motion but double stance). It tracks the stance the plant
    stepped in itself: commands act `command_delay` ticks late, and so do their stance switches.
    """

    def __init__(
        self, spec: EpisodeSpec, kin: RobotKinematics | None = None, estimate: bool = True
    ) -> None:
        self.targets = MotionTargets(episode_motion(spec.motion, spec.seed, spec.duration))
        self.controller = make_controller(spec.controller, kin, self.targets)
        self.kin = self.controller.kin
        self.gated = spec.motion != "double"
        self.estimator = Estimator(self.kin, CONTROL_DT) if estimate or self.gated else None
        self.first = self.targets.target(0)  # the plant is reset in its posture and stance
        self.delay = spec.command_delay
        self._reset_stances()

    def _reset_stances(self) -> None:
        self._stance = self.first.stance  # the stance the plant stepped in to reach this tick
        self._stances = CommandPipe(self.delay, self.first.stance)
        self._started = False

    def reset(self, rng: np.random.Generator) -> None:
        """Start the episode; `rng` is its "controller" generator (gss.episode.spec)."""
        self.controller.reset(rng)
        self._reset_stances()

    def stance_state(self) -> tuple[tuple[str, ...], CommandPipe, bool]:
        """The stance bookkeeping between ticks (copies), for a branch (gss.episode.branching)."""
        return self._stance, copy.deepcopy(self._stances), self._started

    def load_stance_state(self, state: tuple[tuple[str, ...], CommandPipe, bool]) -> None:
        stance, stances, started = state
        self._stance, self._stances, self._started = stance, copy.deepcopy(stances), started

    def observe(
        self, reading: SensorReading, pose: np.ndarray, vel: np.ndarray, acc: np.ndarray
    ) -> tuple[np.ndarray | None, Target]:
        """The estimate x(k) from sensors(k) and platform(k), and the target the next command
        acts on; the runner records both even at the episode's last tick."""
        x = None
        if self.estimator is not None:
            if not self._started:
                self.estimator.reset((pose, vel, acc), self._stance)
                self._started = True
            x = self.estimator.update(reading, pose, vel, acc, self._stance)
        return x, self.controller.current_target()

    def command(
        self,
        reading: SensorReading,
        pose: np.ndarray,
        vel: np.ndarray,
        acc: np.ndarray,
        x: np.ndarray | None,
        target: Target,
    ) -> StepOutput:
        """command(k) for what `observe` returned at this tick."""
        self._stance = self._stances.push(target.stance)  # the stance of the step it drives
        loads = reading.ft[:, 2] if self.gated else None
        pos, cmd_vel = self.controller.command(pose, vel, acc, x, loads)
        return StepOutput(pos, cmd_vel, target.stance, target.theta, x, self.controller.last)

    def step(
        self, reading: SensorReading, pose: np.ndarray, vel: np.ndarray, acc: np.ndarray
    ) -> StepOutput:
        """One whole tick: observe, then command."""
        x, target = self.observe(reading, pose, vel, acc)
        return self.command(reading, pose, vel, acc, x, target)


class PlantStep:
    """The plant's side of a tick: until a first command acts it holds the posture it was reset
    in; a command's stance switches the support (lift-off, touchdown) before the step."""

    def __init__(self, plant: Plant, first: Target) -> None:
        self.plant = plant
        self.first = first
        self.hold: Command = (first.theta, None, first.stance)

    def reset(self, rng: np.random.Generator, platform_pose: np.ndarray) -> SensorReading:
        """Put the robot on the platform in the motion's first posture and stance."""
        return self.plant.reset(
            rng, platform_pose=platform_pose, posture=self.first.theta, stance=self.first.stance
        )

    def step(
        self,
        command: Command | None,
        pose: np.ndarray,
        vel: np.ndarray,
        acc: np.ndarray,
        push: np.ndarray,
    ) -> SensorReading:
        """The step k → k+1 under `command` (None: the hold), towards platform(k+1), with the
        torso push of platform(k) acting during it."""
        pos, cmd_vel, stance = command if command is not None else self.hold
        plant = self.plant
        if hasattr(plant, "set_stance") and set(stance) != set(plant.stance):
            plant.set_stance(stance)  # lift-off or touchdown (real hardware has no such call)
        return plant.step(pos, cmd_vel, pose, vel, acc, push)
