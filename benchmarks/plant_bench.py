"""Plant cost: wall time per simulated second against bare pybullet stepping, and per-part costs.

Run: python benchmarks/plant_bench.py [--seconds 10]. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as pb

from gss.episode.run import run_episode
from gss.episode.spec import EpisodeSpec
from robot_io.pybullet_plant import PlantConfig, PybulletPlant


def _per_call(fn, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def _drive(plant: PybulletPlant, sub: int) -> None:
    """What plant.step does for the platform in one tick (interpolate, convert, drive x5)."""
    from robot_io.frames import euler321_quaternion, euler_rates_to_angular_velocity

    z = np.zeros(6)
    poses, vels = plant._platform_substeps((z, z, z), (z, z, z))
    quats = euler321_quaternion(poses[:, 3:])
    omegas = euler_rates_to_angular_velocity(poses[:, 3:], vels[:, 3:])
    for i in range(sub):
        plant._drive_platform(poses[i], quats[i], vels[i, :3], omegas[i])


class _TimedPlant(PybulletPlant):
    """The plant with its ticks and its own stepSimulation calls timed, inside a real episode
    (a moving platform and changing contacts cost pybullet more than a still world does)."""

    def __init__(self, *a, **k) -> None:
        self.step_s = self.physics_s = 0.0
        super().__init__(*a, **k)

    def _build_world(self) -> None:
        super()._build_world()
        bare = self._pb_step

        def timed() -> None:
            t = time.perf_counter()
            bare()
            self.physics_s += time.perf_counter() - t

        self._pb_step = timed

    def step(self, *a, **k):
        t = time.perf_counter()
        out = super().step(*a, **k)
        self.step_s += time.perf_counter() - t
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    args = ap.parse_args()
    sim_s = args.seconds

    # 1. A plant episode (fixed posture on a moving platform, sensor noise on).
    res = run_episode(EpisodeSpec("table9-row1", seed=0, duration=sim_s), estimate=False)
    episode_per_s = res.wall_time / (res.ticks * 0.005)
    res_x = run_episode(EpisodeSpec("table9-row1", seed=0, duration=sim_s), estimate=True)
    with_estimator_per_s = res_x.wall_time / (res_x.ticks * 0.005)

    timed = _TimedPlant(PlantConfig())
    res_t = run_episode(
        EpisodeSpec("sim-tilt", seed=1000, duration=sim_s, motion="single", controller="TC1"),
        plant=timed,
    )
    timed.close()

    # 2. Bare pybullet stepping of the same world with the same physics step and solver.
    plant = PybulletPlant()
    plant.reset(0)
    c = plant.bullet
    n_phys = round(sim_s / plant.config.physics_dt)
    start = time.perf_counter()
    for _ in range(n_phys):
        c.stepSimulation()
    bare_per_s = (time.perf_counter() - start) / sim_s

    # 3. Parts of one tick, each timed on its own on a live plant.
    plant.reset(0)
    z = np.zeros(6)
    n = 2000
    sub = plant.config.substeps
    parts = {
        "platform interpolation + drive (x5)": _per_call(lambda: _drive(plant, sub), n),
        "servo command": _per_call(plant._apply_command, n),
        "stepSimulation (x5)": _per_call(lambda: [c.stepSimulation() for _ in range(sub)], n // 4),
        "F/T + contact points (x5)": _per_call(
            lambda: [
                (
                    c.getJointStates(plant.robot_id, plant.sole_ids),
                    c.getContactPoints(plant.robot_id, plant.platform_id),
                )
                for _ in range(sub)
            ],
            n,
        ),
        "sensors + truth (end of tick)": _per_call(
            lambda: plant._finish_tick(
                np.zeros((2, 6)), np.array([0, 0, 0, 1.0]), 5, 0.005, judge=False
            ),
            n,
        ),
    }
    tick = _per_call(lambda: plant.step(plant.nominal_posture, None, z, z, z), n)
    plant.close()

    print(f"{'':38s}{'wall s / sim s':>16s}")
    print(f"{'plant episode (sensors, truth, noise)':38s}{episode_per_s:16.3f}")
    print(f"{'bare pybullet stepping':38s}{bare_per_s:16.3f}")
    print(f"{'ratio plant / bare':38s}{episode_per_s / bare_per_s:16.2f}")
    print(f"{'episode with the 113-variable estimator':38s}{with_estimator_per_s:16.3f}")
    print(f"\nreal-time factor of the plant: {1 / episode_per_s:.1f}x")
    n = res_t.ticks
    print(
        f"TC1 on one leg on sim-tilt: plant.step {timed.step_s / n * 1e6:.0f} µs, its own "
        f"stepSimulation calls {timed.physics_s / n * 1e6:.0f} µs per tick → "
        f"{timed.step_s / timed.physics_s:.2f}x"
    )
    print(f"\n{'part of one 5 ms control tick':38s}{'µs':>10s}")
    for name, sec in parts.items():
        print(f"{name:38s}{sec * 1e6:10.1f}")
    print(f"{'whole plant.step()':38s}{tick * 1e6:10.1f}")
    print(f"\npybullet {pb.getAPIVersion()} numSolverIterations={PlantConfig().solver_iterations}")


if __name__ == "__main__":
    main()
