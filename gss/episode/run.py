"""One seeded episode of the robot on the moving platform, in one process.

The fast path for batch work (evaluation, data generation): the platform's trajectory, the plant
and the stabilizer's step in one loop, every tick recorded. The co-simulation nodes run the same
two steps (gss.episode.steps) over a bus.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gss.catalog import CONTROL_DT, LEARNED, parse_controller
from gss.control.actions import N_ACTIONS
from gss.control.reward import reward
from gss.control.targets import stance_code
from gss.episode.spec import EpisodeSpec, episode_rngs, platform_trajectory
from gss.episode.steps import Command, PlantStep, StabilizerStep
from gss.estimation import N_VARIABLES
from gss.timeline import CommandPipe
from robot_io.frames import euler321_matrix
from robot_io.pybullet_plant import PlantConfig, PybulletPlant


@dataclass
class EpisodeResult:
    spec: EpisodeSpec
    success: bool
    failure_time: float
    failure_reason: str
    ticks: int
    wall_time: float
    signals: dict[str, np.ndarray] = field(repr=False)
    # Ground truth and solver flags for the fall diagnosis (gss.studies.fall_diagnosis), not
    # recorded: joint_torque (n, 12), sole_platform (n, 2, 3) sole positions in the platform frame,
    # rejected (n,) the control law's damped fallback.
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    # Seconds the contact gate held the motion at lift-offs (gss.control.gating): how long the
    # robot waited for its swing foot to unload and its balance point to reach the stance sole.
    liftoff_wait_s: float = 0.0
    # The mean delay of the episode's touchdowns against the plan's, from the landing sole's F/T
    # (s; negative: early; None without a touchdown): gss.control.gating, docs/motions.md.
    touchdown_delay_s: float | None = None

    def summary(self) -> dict:
        s = self.signals
        return {
            **asdict(self.spec),
            "success": self.success,
            "failure_time": None if np.isnan(self.failure_time) else self.failure_time,
            "failure_reason": self.failure_reason,
            "ticks": self.ticks,
            "simulated_s": self.ticks * CONTROL_DT,
            "wall_s": round(self.wall_time, 3),
            "max_platform_tilt_deg": float(np.degrees(np.abs(s["platform_pose"][:, 3:5]).max())),
            "max_flip_deg": float(np.degrees(np.abs(s["flip"]).max())),
            "min_support_margin_m": float(np.nanmin(s["support_margin"])),
            "impacts": int(np.count_nonzero(np.diff(s["impact"].astype(int)) == 1)),
            "liftoff_wait_s": self.liftoff_wait_s,
            "touchdown_delay_s": self.touchdown_delay_s,
        }

    def save(self, out_dir: Path, overwrite: bool = False) -> Path:
        """Write `<out>/episode_<seed>.rrd` (every tick, the recorder node's layout: schema
        messages, 3D scene, viewer blueprint) and then its JSON summary beside it; an existing
        file is replaced only with ``overwrite``."""
        from gss.recording.layout import episode_file, refuse_overwrite
        from gss.recording.rrd_writer import write_signals

        path = episode_file(out_dir, self.spec.seed)
        refuse_overwrite(path, overwrite)
        out_dir.mkdir(parents=True, exist_ok=True)
        return write_signals(path, self.signals, self.summary())


def run_episode(
    spec: EpisodeSpec,
    plant: PybulletPlant | None = None,
    on_tick: Callable[[int, int], None] | None = None,
    on_control: Callable[[int, object], None] | None = None,
    estimate: bool = True,
) -> EpisodeResult:
    """Run one episode of `spec.controller` on `spec.motion`; `on_tick(k, n)` reports progress.

    `estimate` records the 113 system variables x every tick (sensor data only; the learned
    stabilizer needs them, and the gated motions run the estimator anyway). `on_control(k,
    controller)` sees the controller right after its tick-k command (studies read its task
    model there, e.g. the analytic B to check the learned mapping against).
    """
    spec.validate()
    if parse_controller(spec.controller)[0] == LEARNED and not estimate:
        raise ValueError("the learned stabilizer needs the estimator (estimate=True)")
    own_plant = plant is None
    plant = plant or PybulletPlant(PlantConfig(sensor_noise=spec.sensor_noise))
    dt = plant.config.control_dt
    rngs = episode_rngs(spec.seed)
    traj = platform_trajectory(spec, dt)
    n = len(traj.t) - 1
    rec = {
        "t": np.zeros(n + 1),
        "joint_pos": np.zeros((n + 1, 12)),
        "gyro": np.zeros((n + 1, 3)),
        "accel": np.zeros((n + 1, 3)),
        "ft": np.zeros((n + 1, 2, 6)),
        "com": np.zeros((n + 1, 3)),
        "zmp": np.zeros((n + 1, 3)),
        "flip": np.zeros((n + 1, 2)),
        "support_margin": np.zeros(n + 1),
        "zmp_support": np.zeros((n + 1, 2)),
        "support_extent": np.zeros((n + 1, 4)),
        "failed": np.zeros(n + 1, dtype=bool),
        "command_pos": np.zeros((n + 1, 12)),
        "command_vel": np.zeros((n + 1, 12)),
        "command_stance": np.zeros(n + 1, dtype=np.int8),
        "ddtheta": np.zeros((n + 1, 12)),
        "active": np.zeros((n + 1, N_ACTIONS), dtype=np.int8),
        "level": np.zeros((n + 1, N_ACTIONS), dtype=np.int8),
        "q": np.zeros((n + 1, N_ACTIONS)),
        "theta_d": np.zeros((n + 1, 12)),
        "stance": np.zeros(n + 1, dtype=np.int8),
        "reward": np.zeros(n + 1),
    }
    if estimate:
        rec["x"] = np.zeros((n + 1, N_VARIABLES))
    diag = {
        "joint_torque": np.zeros((n + 1, 12)),
        "sole_world": np.zeros((n + 1, 2, 3)),
        "rejected": np.zeros(n + 1, dtype=bool),
    }
    start = time.perf_counter()
    try:
        stabilizer = StabilizerStep(spec, None, estimate)
        stabilizer.reset(rngs["controller"])
        controller = stabilizer.controller
        plant_step = PlantStep(plant, stabilizer.first)
        reading = plant_step.reset(rngs["sensors"], traj.pose[0])
        span = plant.params.upper - plant.params.lower
        # the commands computed and not yet at the servos (None: the plant holds its posture)
        pipe: CommandPipe[Command | None] = CommandPipe(spec.command_delay, None)
        k = 0
        while True:
            truth = plant.truth
            rec["t"][k] = reading.sim_time
            rec["joint_pos"][k] = reading.joint_pos
            rec["gyro"][k] = reading.gyro
            rec["accel"][k] = reading.accel
            rec["ft"][k] = reading.ft
            rec["com"][k] = truth.com
            rec["zmp"][k] = truth.zmp
            rec["flip"][k] = truth.flip
            rec["support_margin"][k] = truth.support_margin
            rec["zmp_support"][k] = truth.zmp_support
            rec["support_extent"][k] = truth.support_extent
            rec["failed"][k] = truth.failed
            diag["joint_torque"][k] = truth.joint_torque
            diag["sole_world"][k] = truth.sole_pos
            pose, vel, acc = traj.pose[k], traj.vel[k], traj.acc[k]
            x_k, target = stabilizer.observe(reading, pose, vel, acc)
            if estimate:
                rec["x"][k] = x_k
            rec["theta_d"][k] = target.theta
            rec["stance"][k] = stance_code(target.stance)
            rec["reward"][k] = reward(target.theta, reading.joint_pos, span, truth.failed)
            if k == n or (truth.failed and spec.stop_on_failure):
                break
            out = stabilizer.command(reading, pose, vel, acc, x_k, target)
            if on_control is not None:
                on_control(k, controller)
            last = out.last
            rec["command_pos"][k], rec["command_vel"][k] = out.pos, out.vel
            rec["command_stance"][k] = rec["stance"][k]
            rec["ddtheta"][k], rec["active"][k], rec["level"][k], rec["q"][k] = (
                last.ddtheta,
                last.active,
                last.level,
                last.q,
            )
            diag["rejected"][k] = last.rejected
            reading = plant_step.step(
                pipe.push(out.command),
                traj.pose[k + 1],
                traj.vel[k + 1],
                traj.acc[k + 1],
                traj.push[k],
            )
            k += 1
            if on_tick is not None:
                on_tick(k, n)
        truth = plant.truth
    finally:
        if own_plant:
            plant.close()
    wall = time.perf_counter() - start
    signals = {key: v[: k + 1] for key, v in rec.items()}
    signals.update(
        platform_pose=traj.pose[: k + 1],
        platform_vel=traj.vel[: k + 1],
        impact=traj.impact[: k + 1],
        push=traj.push[: k + 1],
    )
    diagnostics = {key: v[: k + 1] for key, v in diag.items()}
    diagnostics["sole_platform"] = _in_platform_frame(
        diagnostics.pop("sole_world"), traj.pose[: k + 1]
    )
    return EpisodeResult(
        spec,
        not truth.failed,
        truth.failure_time,
        truth.failure_reason,
        k,
        wall,
        signals,
        diagnostics,
        round(controller.gate.state.liftoff_wait * dt, 3),
        controller.gate.state.touchdown_delay_s(dt),
    )


def _in_platform_frame(points: np.ndarray, platform_pose: np.ndarray) -> np.ndarray:
    """World points (n, m, 3) in the platform frame of each tick's pose (n, 6)."""
    rot = euler321_matrix(platform_pose[:, 3:])
    return np.einsum("nji,nmj->nmi", rot, points - platform_pose[:, None, :3])
