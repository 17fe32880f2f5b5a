"""Independent platform futures from one moment of a trajectory (docs/design.md#headroom).

A study that asks "what would happen from here" under the platform's randomness, and not under
the one future an episode happens to have, needs futures that are continuous with the platform's
state at the branch point and otherwise independent of the episode's own. `branch(traj, k, rng)`
keeps the trajectory up to sample k and draws the rest afresh from `rng`:

- An axis at rest starts the preset's process again: a dwell, then random moves.
- An axis in a move is in one of the preset's cycloidal moves, but which one the state does not
  say: pose, rate and acceleration fix the move once its duration T is chosen (the ratio of
  acceleration to rate gives the phase, the rate then the distance). So T is drawn uniformly
  among the durations whose move is consistent with the state and the preset (target and start
  inside the amplitude, peak rate and acceleration inside the limits), that move finishes, and
  the process goes on from its target. The episode's own target is never used.
- Impacts started by sample k play out (the pulse and its return); the next impact time is
  drawn from its distribution given that none has started since the last one, i.e. uniform
  over what is left of the gap; later ones follow the preset's intervals.

Pose, rate and acceleration stay exact derivatives of each other, so the contacts see a smooth
platform.
"""

from __future__ import annotations

import numpy as np

from platform_sim.impacts import ImpactConfig, ImpactSchedule, apply_impacts
from platform_sim.motion import (
    MIN_MOVE_TIME,
    TWO_PI,
    MotionPlan,
    Moves,
    PlatformTrajectory,
    draw_moves,
    sample_axis,
)
from platform_sim.presets import PlatformPreset


def branch(traj: PlatformTrajectory, k: int, rng: np.random.Generator) -> PlatformTrajectory:
    """`traj` up to and including sample k, then a future drawn from `rng` (same length).

    Needs a trajectory from `generate_motion` (it carries its plan); k = the last sample shared.
    """
    plan = traj.plan
    if plan is None:
        raise ValueError("this trajectory has no motion plan to branch (use generate_motion)")
    if plan.preset.regimes:
        raise ValueError(
            f"futures of the alternating preset {plan.preset.name!r} are not drawn (its "
            "regime schedule has no continuation); branch a plain preset"
        )
    n = traj.t.size
    if not 0 <= k < n:
        raise IndexError(f"sample {k} outside trajectory of {n} samples")
    now = max(0.0, float(traj.t[k]) - plan.offset)  # in the plan's own time
    motion_rng, impact_rng = rng.spawn(2)
    axis_rngs = motion_rng.spawn(6)
    # the still lead-in before the plan's t = 0 is part of the episode, not of its randomness
    k = max(k, int(round(plan.offset / traj.dt)) - 1)
    tail = traj.t[k + 1 :] - plan.offset
    pose, vel, acc = traj.pose.copy(), traj.vel.copy(), traj.acc.copy()
    p = plan.preset
    moves: dict[int, Moves] = {}
    for i, axis in plan.moves.items():
        moves[i] = _continue_axis(axis, now, p, i, axis_rngs[i], plan.t_end)
        pose[k + 1 :, i], vel[k + 1 :, i], acc[k + 1 :, i] = sample_axis(tail, moves[i])
    impact, push = traj.impact.copy(), traj.push.copy()
    schedule = plan.schedule
    if plan.impacts is not None:
        schedule = continue_schedule(plan.impacts, plan.schedule, now, impact_rng, plan.t_end)
        base = (pose[k + 1 :], vel[k + 1 :], acc[k + 1 :])
        impact[k + 1 :], push[k + 1 :] = apply_impacts(plan.impacts, schedule, tail, *base)
    new_plan = MotionPlan(p, moves, plan.impacts, schedule, plan.t_end, plan.offset)
    return PlatformTrajectory(
        traj.t.copy(),
        pose,
        vel,
        acc,
        impact,
        push,
        traj.dt,
        schedule.times + plan.offset,
        new_plan,
    )


_DURATIONS = 512  # candidate durations tried for a move in progress


def _continue_axis(
    axis: Moves, now: float, preset: PlatformPreset, i: int, rng: np.random.Generator, t_end: float
) -> Moves:
    """The axis's moves from `now`: a move consistent with its state there (if it is moving),
    then fresh ones from the moment it comes to rest."""
    x, v, a = (float(c[0]) for c in sample_axis(np.array([now]), axis))
    amp, vmax, amax = preset.amplitude[i], preset.max_vel[i], preset.max_acc[i]
    current = consistent_move(x, v, a, amp, vmax, amax, preset.speed_fraction, rng) if v else None
    if current is None:  # at rest: the process starts again from here
        current = (np.array([now]), np.ones(1), np.array([x]), np.array([x]))
        rest_from = now
    else:
        elapsed, T, x0, goal = current
        current = (np.array([now - elapsed]), np.array([T]), np.array([x0]), np.array([goal]))
        rest_from = now - elapsed + T
    fresh = draw_moves(
        rng, amp, vmax, amax, preset.dwell, preset.speed_fraction, rest_from, current[3][0], t_end
    )
    return tuple(np.concatenate(pair) for pair in zip(current, fresh, strict=True))


def consistent_move(
    x: float,
    v: float,
    a: float,
    amp: float,
    vmax: float,
    amax: float,
    frac: tuple[float, float],
    rng: np.random.Generator,
) -> tuple[float, float, float, float] | None:
    """A cycloidal move (time into it, duration, start, target) through pose x, rate v ≠ 0 and
    acceleration a, its duration uniform over those the preset allows; None if none does.

    x = x0 + D (s − sin 2πs / 2π), v = D/T (1 − cos 2πs), a = 2π D/T² sin 2πs: a/v = (2π/T)
    cot(πs) gives the phase s of each duration T, v the distance D.
    """
    dist_max = 2.0 * amp
    t_max = max(2.0 * dist_max / (frac[0] * vmax), np.sqrt(TWO_PI * dist_max / (frac[0] * amax)))
    T = np.geomspace(MIN_MOVE_TIME, max(t_max, MIN_MOVE_TIME * 1.001), _DURATIONS)
    s = np.arctan2(TWO_PI * abs(v), np.sign(v) * a * T) / np.pi  # arccot(aT / 2πv) / π
    arg = TWO_PI * s
    with np.errstate(divide="ignore", invalid="ignore"):
        D = v * T / (1.0 - np.cos(arg))
    x0 = x - D * (s - np.sin(arg) / TWO_PI)
    tol = 1e-9
    ok = (
        np.isfinite(D)
        & (s > 0)
        & (s < 1)
        & (np.abs(x0) <= amp + tol)
        & (np.abs(x0 + D) <= amp + tol)
        & (2.0 * np.abs(D) / T <= vmax + tol)
        & (TWO_PI * np.abs(D) / T**2 <= amax + tol)
    )
    if not ok.any():
        return None
    j = int(rng.choice(np.flatnonzero(ok)))
    return float(s[j] * T[j]), float(T[j]), float(x0[j]), float(x0[j] + D[j])


def continue_schedule(
    config: ImpactConfig,
    schedule: ImpactSchedule,
    now: float,
    rng: np.random.Generator,
    t_end: float,
) -> ImpactSchedule:
    """The impacts started by `now`, then fresh ones: the next uniform over what is left of its
    gap (the first in [first_after, first_after + lo], each later lo to hi after the one
    before), given that none started in between."""
    lo, hi = config.interval
    started = schedule.times <= now
    if started.any():
        last = float(schedule.times[started][-1])
        a, b = last + lo, last + hi
    else:
        a, b = config.first_after, config.first_after + lo
    t_next = float(rng.uniform(max(a, now), b)) if now < b else now
    times = []
    while t_next + config.active_duration <= t_end:
        times.append(t_next)
        t_next += float(rng.uniform(lo, hi))
    m = len(times)
    axes = np.asarray(config.axes)
    new = ImpactSchedule(
        np.array(times),
        axes[rng.integers(0, axes.size, m)],
        np.where(rng.random(m) < 0.5, -1.0, 1.0),
        rng.uniform(-np.pi, np.pi, m),
    )
    keep = np.flatnonzero(started)
    return ImpactSchedule(
        *(
            np.concatenate((old[keep], fresh))
            for old, fresh in zip(
                (schedule.times, schedule.axis, schedule.sign, schedule.heading),
                (new.times, new.axis, new.sign, new.heading),
                strict=True,
            )
        )
    )
