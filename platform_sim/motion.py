"""Seeded random amplitude-limited platform motion (docs/design.md#platform).

Each moving axis independently runs rest-to-rest moves to random targets uniform in [-A, A].
A move is cycloidal, x = x0 + D (s - sin(2 pi s) / (2 pi)), s = t / T, so velocity and
acceleration start and end at 0 and acceleration is continuous. Its duration T is chosen so the
peak velocity 2|D|/T and peak acceleration 2 pi |D| / T^2 are at most a random fraction of the
limits, and moves are separated by random dwells. The limits therefore hold at every sample by
construction (the profile is monotone between two targets inside the amplitude), and velocity and
acceleration are the exact derivatives of the pose, which the contacts in the plant depend on.

Limits apply to the pose coordinates, i.e. to Euler-angle rates for the angles; robot_io.frames
turns those into the world angular velocity and acceleration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from platform_sim.impacts import ImpactConfig, ImpactSchedule, apply_impacts, draw_schedule
from platform_sim.presets import PlatformPreset, get_preset

TWO_PI = 2.0 * np.pi
MIN_MOVE_TIME = 0.2  # s; keeps tiny moves from becoming sub-sample blips
_BATCH = 64  # moves drawn per batch; fixed, so a longer run extends a shorter one (same seed)


@dataclass(frozen=True)
class PlatformState:
    """The platform at one sample: pose [x, y, z, θ1, θ2, θ3] and its derivatives (SI)."""

    k: int
    t: float
    pose: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    impact: bool
    push: np.ndarray


Moves = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # start, duration, origin, target


@dataclass(frozen=True)
class MotionPlan:
    """What a trajectory was sampled from: each moving axis's moves, the impact schedule, and
    where the plan's own time 0 sits on the trajectory's time axis (a still lead-in)."""

    preset: PlatformPreset
    moves: dict[int, Moves]  # by pose axis
    impacts: ImpactConfig | None
    schedule: ImpactSchedule
    t_end: float  # the plan's last sample time (own time)
    offset: float = 0.0  # s of the trajectory before the plan's t = 0
    # an alternating preset's stretches: start times (own time) and the index of each's regime
    regime_starts: np.ndarray = field(default_factory=lambda: np.zeros(0))
    regime_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def regime_at(self, t: np.ndarray) -> np.ndarray:
        """The index in `preset.regimes` of the regime at trajectory times t (−1: not alternating,
        or the still lead-in)."""
        own = np.asarray(t, dtype=float) - self.offset
        if not self.regime_starts.size:
            return np.full(own.shape, -1)
        at = np.searchsorted(self.regime_starts, own, side="right") - 1
        return np.where(at >= 0, self.regime_index[np.maximum(at, 0)], -1)


@dataclass
class PlatformTrajectory:
    """A sampled platform trajectory; arrays share the sample axis N."""

    t: np.ndarray  # (N,) s
    pose: np.ndarray  # (N, 6) m, rad
    vel: np.ndarray  # (N, 6) m/s, rad/s (Euler-angle rates)
    acc: np.ndarray  # (N, 6) m/s², rad/s²
    impact: np.ndarray  # (N,) int8, 1 while an impact is active
    push: np.ndarray  # (N, 3) torso push force, world frame, N
    dt: float
    impact_times: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (M,) start times, s
    plan: MotionPlan | None = None  # what it was sampled from (platform_sim.futures branches it)

    def __len__(self) -> int:
        return self.t.size

    def at(self, k: int) -> PlatformState:
        """The state at sample k (IndexError outside the trajectory)."""
        if not 0 <= k < self.t.size:
            raise IndexError(f"sample {k} outside trajectory of {self.t.size} samples")
        return PlatformState(
            int(k),
            float(self.t[k]),
            self.pose[k].copy(),
            self.vel[k].copy(),
            self.acc[k].copy(),
            bool(self.impact[k]),
            self.push[k].copy(),
        )


def _axis_moves(rng: np.random.Generator, preset: PlatformPreset, i: int, t_end: float) -> Moves:
    """Start time, duration, start position and target of each move of pose axis i.

    A leading zero-length "move" at t = 0 holds the axis at 0 until the first real move.
    """
    head = (np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1))
    drawn = draw_moves(
        rng,
        preset.amplitude[i],
        preset.max_vel[i],
        preset.max_acc[i],
        preset.dwell,
        preset.speed_fraction,
        0.0,
        0.0,
        t_end,
    )
    return tuple(np.concatenate(a) for a in zip(head, drawn, strict=True))


def _regime_moves(
    axis_rngs: list[np.random.Generator],
    schedule_rng: np.random.Generator,
    preset: PlatformPreset,
    t_end: float,
) -> tuple[dict[int, Moves], np.ndarray, np.ndarray]:
    """Every axis's moves under an alternating preset: stretches of regime_s s, one regime each,
    in turn from a random first one. Within a stretch the regime's axes move as that preset
    would; each returns to 0 by the stretch's end, so the next regime starts from the level
    platform at rest. Also the stretches' start times and regime indices."""
    regimes = preset.regimes
    first = int(schedule_rng.integers(len(regimes)))
    moves: dict[int, list[Moves]] = {i: [] for i in preset.moving_axes}
    a, n = 0.0, 0
    starts, index = [], []
    while a <= t_end:
        b = a + float(schedule_rng.uniform(*preset.regime_s))
        starts.append(a)
        index.append((first + n) % len(regimes))
        r = regimes[index[-1]]
        for i in r.moving_axes:
            amp, vmax, amax = r.amplitude[i], r.max_vel[i], r.max_acc[i]
            stop = b - _return_time(amp, vmax, amax)  # room to come back from anywhere
            t0, T, x0, goal = draw_moves(
                axis_rngs[i], amp, vmax, amax, r.dwell, r.speed_fraction, a, 0.0, stop
            )
            keep = t0 + T <= stop
            t0, T, x0, goal = t0[keep], T[keep], x0[keep], goal[keep]
            if goal.size and goal[-1] != 0.0:
                back = _return_time(abs(goal[-1]), vmax, amax)
                t0, T = np.append(t0, b - back), np.append(T, back)
                x0, goal = np.append(x0, goal[-1]), np.append(goal, 0.0)
            moves[i].append((t0, T, x0, goal))
        a, n = b, n + 1
    head = (np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1))
    joined = {
        i: tuple(np.concatenate(cols) for cols in zip(head, *parts, strict=True))
        for i, parts in moves.items()
    }
    return joined, np.array(starts), np.array(index, dtype=int)


def _return_time(dist: float, vmax: float, amax: float) -> float:
    """The shortest cycloidal move over `dist` within the limits (and MIN_MOVE_TIME)."""
    return max(2.0 * dist / vmax, float(np.sqrt(TWO_PI * dist / amax)), MIN_MOVE_TIME)


def draw_moves(
    rng: np.random.Generator,
    amp: float,
    vmax: float,
    amax: float,
    dwell: tuple[float, float],
    frac: tuple[float, float],
    t_from: float,
    x_from: float,
    t_end: float,
) -> Moves:
    """The moves of one axis at rest in `x_from` at `t_from`: a random dwell, then moves to
    random targets with random dwells between them, until `t_end`."""
    starts, durations, origins, targets = [], [], [], []
    t_next, x = t_from + rng.uniform(*dwell), x_from
    while t_next <= t_end:
        goal = rng.uniform(-amp, amp, _BATCH)
        fv = rng.uniform(*frac, _BATCH)
        fa = rng.uniform(*frac, _BATCH)
        rest = rng.uniform(*dwell, _BATCH)
        x0 = np.concatenate(([x], goal[:-1]))
        dist = np.abs(goal - x0)
        T = np.maximum.reduce(
            [
                2.0 * dist / (fv * vmax),
                np.sqrt(TWO_PI * dist / (fa * amax)),
                np.full(_BATCH, MIN_MOVE_TIME),
            ]
        )
        period = T + rest
        t0 = t_next + np.concatenate(([0.0], np.cumsum(period[:-1])))
        starts.append(t0)
        durations.append(T)
        origins.append(x0)
        targets.append(goal)
        t_next, x = t0[-1] + period[-1], goal[-1]
    if not starts:
        return tuple(np.zeros(0) for _ in range(4))
    return tuple(np.concatenate(a) for a in (starts, durations, origins, targets))


def sample_axis(t: np.ndarray, moves: Moves) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate the piecewise cycloidal profile of one axis at all sample times."""
    t0, T, x0, goal = moves
    seg = np.searchsorted(t0, t, side="right") - 1
    since = t - t0[seg]
    pos = goal[seg]  # dwelling at the target unless inside the move
    vel = np.zeros_like(t)
    acc = np.zeros_like(t)
    m = np.flatnonzero(since < T[seg])
    sm = seg[m]
    s = since[m] / T[sm]
    dist = goal[sm] - x0[sm]
    arg = TWO_PI * s
    pos[m] = x0[sm] + dist * (s - np.sin(arg) / TWO_PI)
    vel[m] = dist / T[sm] * (1.0 - np.cos(arg))
    acc[m] = TWO_PI * dist / T[sm] ** 2 * np.sin(arg)
    return pos, vel, acc


def _resolve(preset: PlatformPreset | str) -> PlatformPreset:
    return get_preset(preset) if isinstance(preset, str) else preset


def generate_motion(
    preset: PlatformPreset | str,
    rng: np.random.Generator,
    duration: float,
    dt: float = 0.001,
    impacts: ImpactConfig | None = None,
) -> PlatformTrajectory:
    """Sample a random platform trajectory on t = 0, dt, ..., duration.

    Randomness comes only from `rng`: it spawns one child for the motion (one grandchild per
    axis) and one for the impacts, so switching impacts on does not change the motion. Spawning
    advances `rng`, so pass a fresh generator from the seed for a reproducible trajectory.
    """
    preset = _resolve(preset)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    if not (np.isfinite(dt) and 0 < dt <= duration):
        raise ValueError(f"dt must be in (0, duration], got {dt}")
    n = int(np.floor(duration / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    motion_rng, impact_rng = rng.spawn(2)
    axis_rngs = motion_rng.spawn(6)

    pose, vel, acc = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
    if preset.regimes:  # its own stream for the schedule; plain presets draw as they always did
        plan_moves, starts, index = _regime_moves(axis_rngs, motion_rng.spawn(1)[0], preset, t[-1])
    else:
        plan_moves = {i: _axis_moves(axis_rngs[i], preset, i, t[-1]) for i in preset.moving_axes}
        starts, index = np.zeros(0), np.zeros(0, dtype=int)
    for i, moves in plan_moves.items():
        pose[:, i], vel[:, i], acc[:, i] = sample_axis(t, moves)

    if impacts is None:
        schedule = ImpactSchedule(np.zeros(0), np.zeros(0, int), np.zeros(0), np.zeros(0))
        impact, push = np.zeros(n, dtype=np.int8), np.zeros((n, 3))
    else:
        schedule = draw_schedule(impacts, impact_rng, t[-1])
        impact, push = apply_impacts(impacts, schedule, t, pose, vel, acc)
    plan = MotionPlan(preset, plan_moves, impacts, schedule, float(t[-1]), 0.0, starts, index)
    return PlatformTrajectory(t, pose, vel, acc, impact, push, dt, schedule.times, plan)


def delayed(traj: PlatformTrajectory, samples: int) -> PlatformTrajectory:
    """`traj` preceded by `samples` samples at rest in its first pose (impact times shift too).

    The first sample of a generated trajectory is at rest (zero rate and acceleration), so the
    joined trajectory stays consistent in pose, rate and acceleration.
    """
    if samples <= 0:
        return traj

    def pad(a: np.ndarray, value: np.ndarray | float) -> np.ndarray:
        head = np.broadcast_to(value, (samples, *a.shape[1:])).astype(a.dtype)
        return np.concatenate([head, a])

    n = traj.t.size + samples
    return PlatformTrajectory(
        np.arange(n) * traj.dt,
        pad(traj.pose, traj.pose[0]),
        pad(traj.vel, 0.0),
        pad(traj.acc, 0.0),
        pad(traj.impact, 0),
        pad(traj.push, 0.0),
        traj.dt,
        traj.impact_times + samples * traj.dt,
        None
        if traj.plan is None
        else dataclasses.replace(traj.plan, offset=traj.plan.offset + samples * traj.dt),
    )


class PlatformMotion:
    """A pregenerated platform trajectory served sample by sample (streaming use in a node)."""

    def __init__(
        self,
        preset: PlatformPreset | str,
        seed: int | np.random.SeedSequence | np.random.Generator,
        duration: float,
        dt: float = 0.001,
        impacts: ImpactConfig | None = None,
    ) -> None:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.preset = _resolve(preset)
        self.impacts = impacts
        self.dt = dt
        self.trajectory = generate_motion(self.preset, rng, duration, dt, impacts)

    def __len__(self) -> int:
        return len(self.trajectory)

    @property
    def n_samples(self) -> int:
        return len(self.trajectory)

    def state(self, k: int) -> PlatformState:
        """State at sample k, i.e. at time k * dt."""
        return self.trajectory.at(k)
