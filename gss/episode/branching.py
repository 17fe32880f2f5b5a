"""An episode advanced tick by tick that can be saved and continued differently (branched).

Studies that ask what another controller, or another platform future, would have done from a
state of an episode (gss.studies.headroom) run the episode's own tick (`StabilizerStep`,
`PlantStep`, the command pipe: the same as gss.episode.run) through a cursor. `save()` takes
everything the episode carries from one tick to the next: the plant (pybullet's saved state),
the balance controller's commanded state, the estimator and the commands not yet applied.
`load(saved, controller, trajectory)` puts a second cursor of the same episode in that state
with another Table 5 controller (bumpless, as `BalanceController.switch`) and, optionally,
another platform future from that tick on. A cursor that is never loaded reproduces
`run_episode` bit for bit (tested), and loading never disturbs the cursor that saved.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from gss.control.controllers import BalanceController, CommandedState
from gss.control.reward import reward
from gss.episode.spec import EpisodeSpec, episode_rngs, platform_trajectory
from gss.episode.steps import Command, PlantStep, StabilizerStep
from gss.estimation import Estimator
from gss.timeline import CommandPipe
from platform_sim.motion import PlatformTrajectory
from robot_io.plant_types import SensorReading
from robot_io.pybullet_plant import PlantSnapshot, PybulletPlant


@dataclass
class SavedTick:
    """One tick of an episode, as `EpisodeCursor.save` took it (reusable for many loads)."""

    k: int
    plant: PlantSnapshot
    controller: CommandedState
    estimator: Estimator | None
    stances: tuple  # StabilizerStep.stance_state()
    pipe: CommandPipe
    reading: SensorReading
    x: np.ndarray | None
    target: object


class EpisodeCursor:
    """One episode of a balance controller (Table 5 or tracking) stepped on demand.

    Making a cursor resets the plant to the episode's start (cursors of one episode may share a
    plant: the second's reset gives the same state, and `load` restores a saved one).

    After construction and after every `advance` the cursor has observed tick k (the estimate
    and the target the next command acts on); `advance` commands tick k, steps the plant to
    k + 1, observes it and returns its reward (Eq. 19) and whether the robot has fallen.
    """

    def __init__(
        self,
        spec: EpisodeSpec,
        plant: PybulletPlant,
        trajectory: PlatformTrajectory | None = None,
        estimate: bool = False,
    ) -> None:
        spec.validate()
        self.spec = spec
        self.plant = plant
        self.traj = trajectory or platform_trajectory(spec, plant.config.control_dt)
        self.n = len(self.traj.t) - 1
        self.stabilizer = StabilizerStep(spec, plant.kin, estimate)
        if not isinstance(self.stabilizer.controller, BalanceController):
            raise ValueError(f"{spec.controller}: a cursor runs the balance controllers only")
        self.controller: BalanceController = self.stabilizer.controller
        self._span = plant.params.upper - plant.params.lower
        rngs = episode_rngs(spec.seed)
        self.stabilizer.reset(rngs["controller"])
        self.plant_step = PlantStep(plant, self.stabilizer.first)
        self.reading = self.plant_step.reset(rngs["sensors"], self.traj.pose[0])
        self.pipe: CommandPipe[Command | None] = CommandPipe(spec.command_delay, None)
        self.k = 0
        self._observe()

    @property
    def failed(self) -> bool:
        return bool(self.plant.truth.failed)

    @property
    def done(self) -> bool:
        """The episode is over: the last tick is reached or the robot has fallen."""
        return self.k >= self.n or (self.failed and self.spec.stop_on_failure)

    def _observe(self) -> float:
        k, traj = self.k, self.traj
        self.x, self.target = self.stabilizer.observe(
            self.reading, traj.pose[k], traj.vel[k], traj.acc[k]
        )
        return float(reward(self.target.theta, self.reading.joint_pos, self._span, self.failed))

    def advance(self) -> tuple[float, bool]:
        """Command tick k, step to k + 1; (the reward of tick k + 1, fallen)."""
        if self.done:
            raise RuntimeError(f"the episode is over at tick {self.k}")
        k, traj = self.k, self.traj
        out = self.stabilizer.command(
            self.reading, traj.pose[k], traj.vel[k], traj.acc[k], self.x, self.target
        )
        self.reading = self.plant_step.step(
            self.pipe.push(out.command),
            traj.pose[k + 1],
            traj.vel[k + 1],
            traj.acc[k + 1],
            traj.push[k],
        )
        self.k = k + 1
        return self._observe(), self.failed

    def switch(self, name: str) -> None:
        """Go on as another Table 5 controller from the next command (bumpless)."""
        self.controller.switch(name)

    def save(self) -> SavedTick:
        """Everything this episode carries into its next command (the plant included)."""
        st = self.stabilizer
        return SavedTick(
            self.k,
            self.plant.save(),
            self.controller.commanded_state(),
            _fork(st.estimator),
            st.stance_state(),
            copy.deepcopy(self.pipe),
            self.reading,
            None if self.x is None else self.x.copy(),
            self.target,
        )

    def load(
        self,
        saved: SavedTick,
        controller: str | None = None,
        trajectory: PlatformTrajectory | None = None,
    ) -> None:
        """Continue from `saved` (of an episode with the same spec) as `controller` (default:
        the one this cursor was made with), on `trajectory` from tick saved.k on (default: the
        one it has)."""
        self.plant.restore(saved.plant)
        if trajectory is not None:
            self.traj = trajectory
            self.n = len(trajectory.t) - 1
        self.controller.take_over(saved.controller)
        self.controller.switch(controller or self.spec.controller)
        st = self.stabilizer
        st.estimator = _fork(saved.estimator)
        st.load_stance_state(saved.stances)
        self.pipe = copy.deepcopy(saved.pipe)
        self.reading, self.k = saved.reading, saved.k
        self.x = None if saved.x is None else saved.x.copy()
        self.target = saved.target

    def discard(self, saved: SavedTick) -> None:
        """Free the plant state a save holds."""
        self.plant.discard(saved.plant)


def _fork(estimator: Estimator | None) -> Estimator | None:
    """A copy of the estimator's state that shares its kinematic model (pinocchio's scratch
    data is rewritten by every update, so the copies can take turns with one)."""
    if estimator is None:
        return None
    kin = estimator.kin
    shared = {id(kin): kin, id(kin.model): kin.model, id(kin.data): kin.data}
    return copy.deepcopy(estimator, shared)
