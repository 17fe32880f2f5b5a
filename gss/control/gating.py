"""Contact-gated lift-off and touchdown: the measured contact, not the plan's timer, decides.

A reference motion plans its lift-offs and touchdowns on a timer. On a moving platform the
robot may not have shifted its weight by then (the first layer's falls clustered at the first
timed lift-off), and a swing foot may meet the platform early or late. So a controller runs
its motion on a clock of its own, the motion tick, which this gate may hold or advance:

- **Lift-off** (the last double-support tick before a planned single support): the clock holds
  there until the swing foot is unloaded (its sole's F/T normal force below `unload` × weight)
  and the robot's balance point, from the estimated system variables, lies inside the stance
  sole by `com_margin`. A loaded foot never lifts; the plan after it waits. The balance point is
  what the plan itself puts over the stance sole at that lift-off: the CoM's gravity projection
  where the plan's CoM is over the sole (single-leg stance: a quasi-static lift), otherwise the
  measured ZMP (a LIPM gait lifts with its CoM still between the feet and its ZMP on the sole;
  a CoM test would freeze it). `unload` is 25 %: at the end of single-leg stance's weight shift
  on a still platform the position-servoed legs still share 17 % of the weight through the
  closed chain (measured), and lifting the foot is what sheds it.
- **Touchdown** is measured (`touch` × weight on the landing sole's F/T) and can act two ways,
  both off by default because each made the gait worse on a still platform (TE2 stepping,
  seed 0, 20 s; measured): a foot that lands in the last `early_window_s` of its swing puts the
  controller in double support on its landing pose while the plan's clock runs on to its
  touchdown (`landing`; with 0.15 s TE2 fell at 7.6 s); a foot that has not landed by the
  planned touchdown holds the plan for `late_wait_s` (0.2 s, with the clock jumping to the
  touchdown on an early landing: a fall at 5.4 s; a held gait freezes a moving CoM
  reference). With neither it stands. By default the plan's touchdown switches the
  double-support model on, which closes the chain and puts the foot down.

The measured inputs are the two sole loads (N, from the F/T sensors) and x (the estimator's
113 system variables); nothing here reads ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gss.control.targets import MotionTargets
from gss.estimation.system_variables import indices
from gss.motions import STANCE
from robot_io.frames import euler321_matrix
from robot_io.robot_model import RobotParams

_COM = indices(["com.x", "com.y", "com.z"])
_ZMP = indices(["zmp.x", "zmp.y"])
_FLIP = indices(["flip.th1", "flip.th2"])
_PLATFORM_ATTITUDE = indices(["platform.th1", "platform.th2", "platform.th3"])
LEGS = ("L", "R")


@dataclass(frozen=True)
class GateConfig:
    """Thresholds of the contact gate (fractions of the robot's weight, metres, seconds)."""

    unload: float = 0.25  # a swing foot below this share of the weight may lift
    com_margin: float = 0.01  # the CoM's gravity projection this far inside the stance sole
    touch: float = 0.05  # a landing foot above this share of the weight (15 N) has touched down
    early_window_s: float = 0.0  # an early touchdown is taken this close to the planned one
    late_wait_s: float = 0.0  # a late touchdown holds the plan at most this long (see above)


@dataclass
class GateState:
    """What the gate carries between ticks (copied with a controller's commanded state)."""

    held: int = 0  # consecutive ticks the clock has been held at the current tick
    liftoff_wait: int = 0  # ticks held at lift-offs so far in the episode
    touchdown_wait: int = 0  # ticks held at late touchdowns so far
    early_touchdowns: int = 0
    landed_at: int = -1  # the plan's touchdown tick of a foot that has landed early (-1: none)
    # When feet met the platform against the plan's touchdowns (`touchdown_delay_s`): the sum
    # of each touchdown's delay in ticks (negative: before the plan's) and how many there were.
    touchdowns: int = 0
    touchdown_delay: int = 0
    # The swing foot in this single support: "lifting" until it is unloaded, "air", then
    # "down" while it carries load again, `early` ticks before the plan's touchdown.
    swing: str = "lifting"
    early: int = 0
    landing_leg: str = ""  # the leg due down since the plan's touchdown, not yet loaded
    landing_ticks: int = 0  # ticks since that touchdown

    def touchdown_delay_s(self, dt: float) -> float | None:
        """The mean delay of the touchdowns so far (s; negative: ahead of the plan), None
        before the first."""
        return round(self.touchdown_delay * dt / self.touchdowns, 4) if self.touchdowns else None


class ContactGate:
    """The motion clock of one episode's motion (see the module docstring)."""

    def __init__(
        self,
        phase: np.ndarray,
        sole_pos: dict[str, np.ndarray],
        support_centre: np.ndarray,
        com_plan: np.ndarray,
        half_length: float,
        half_width: float,
        weight: float,
        dt: float,
        config: GateConfig | None = None,
    ) -> None:
        """`phase` (N,) the motion's contact phase per tick (gss.motions codes); `sole_pos`
        each sole's planned centre (N, 3), `support_centre` (N, 3) and the planned CoM (N, 3),
        platform frame;
        `half_length`, `half_width` half the sole's length and width (m); `weight` in N."""
        self.cfg = config or GateConfig()
        self.phase = np.asarray(phase, int)
        self.n = len(self.phase)
        single = np.array([len(STANCE[p]) == 1 for p in self.phase])
        self.single = single
        nxt = np.r_[single[1:], single[-1]]
        self.liftoff = ~single & nxt  # the last double-support tick before a single support
        self.touchdown = single & ~nxt  # the last single-support tick before a double support
        self.sole_pos = sole_pos
        self.support_centre = support_centre
        self.half_length = half_length
        self.half_width = half_width
        self.weight = weight
        self.dt = dt
        # Ticks left before each tick's next touchdown (for the early-touchdown window).
        idx = np.arange(self.n)
        td = np.flatnonzero(self.touchdown)
        j = np.searchsorted(td, idx)
        self.next_touchdown = np.full(self.n, -1)
        if td.size:
            self.next_touchdown = np.where(j < len(td), td[np.minimum(j, len(td) - 1)], -1)
        # Per lift-off tick: does the plan itself have its CoM over the stance sole there?
        self.quasi_static = np.zeros(self.n, dtype=bool)
        for k in np.flatnonzero(self.liftoff):
            stance = "R" if self._swing_leg(k + 1) == "L" else "L"
            d = com_plan[k, :2] - sole_pos[stance][k, :2]
            self.quasi_static[k] = self._inside(d, 0.0)
        self.state = GateState()

    def _inside(self, d: np.ndarray, margin: float) -> bool:
        """Whether a horizontal offset from a sole's centre lies inside the sole by `margin`."""
        return bool(
            abs(d[0]) <= self.half_length - margin and abs(d[1]) <= self.half_width - margin
        )

    def reset(self) -> None:
        self.state = GateState()

    def advance(self, tick: int, loads: np.ndarray | None, x: np.ndarray | None) -> int:
        """The motion tick after `tick`, given this control tick's sole loads (L, R; N) and x.

        Without measurements (loads or x None) the plan's timer runs, as before gating.
        """
        k = min(tick, self.n - 1)
        st = self.state
        if st.landed_at >= 0 and k >= st.landed_at:
            st.landed_at = -1  # the plan has caught up with the early touchdown
        if loads is None or x is None or tick >= self.n - 1:
            st.held = 0
            return tick + 1
        self._time_touchdown(k, loads)
        if self.liftoff[k]:
            if not self.may_lift(k, loads, x):
                st.held += 1
                st.liftoff_wait += 1
                return tick
        elif self.single[k]:
            swing = self._swing_leg(k)
            landed = loads[LEGS.index(swing)] > self.cfg.touch * self.weight
            if self.touchdown[k] and not landed:
                if st.held < round(self.cfg.late_wait_s / self.dt):
                    st.held += 1
                    st.touchdown_wait += 1
                    return tick
            elif landed and st.landed_at < 0 and self.next_touchdown[k] > k:
                left = (self.next_touchdown[k] - k) * self.dt
                if left <= self.cfg.early_window_s:
                    st.early_touchdowns += 1
                    st.landed_at = int(self.next_touchdown[k]) + 1
            if self.touchdown[k]:  # the plan puts the foot down now
                if st.swing == "down":  # down ahead of the plan, and it stayed down
                    st.touchdowns += 1
                    st.touchdown_delay -= st.early
                else:
                    st.landing_leg, st.landing_ticks = swing, 0
                st.swing = "lifting"
        st.held = 0
        return tick + 1

    def _time_touchdown(self, k: int, loads: np.ndarray) -> None:
        """Time each touchdown against the plan's from the landing sole's F/T: a swing foot
        that has left the platform and carries load again from some tick of its single support
        on is early by the ticks from there to the plan's touchdown (a brush of the platform
        it leaves again does not count); one still unloaded in the double support after it is
        late until it takes load (or until the next lift-off, if it never does)."""
        st, touch = self.state, self.cfg.touch * self.weight
        if self.single[k]:
            due = int(self.next_touchdown[k])
            loaded = loads[LEGS.index(self._swing_leg(k))] > touch
            if st.swing == "air" and loaded and due >= k:
                st.swing = "down"
                # (held: the clock waits at a late touchdown, late_wait_s)
                st.early = due + 1 - k - (st.held if self.touchdown[k] else 0)
            elif not loaded:
                st.swing = "air"
        elif st.landing_leg:
            loaded = loads[LEGS.index(st.landing_leg)] > touch
            if not loaded:
                st.landing_ticks += 1
            if loaded or self.liftoff[k]:
                st.touchdowns += 1
                st.touchdown_delay += st.landing_ticks
                st.landing_leg = ""

    def landing(self, tick: int) -> int | None:
        """The plan's touchdown tick while a foot that landed early stands on it, else None."""
        at = self.state.landed_at
        return at if 0 <= tick < at else None

    def _swing_leg(self, k: int) -> str:
        """The leg in the air at motion tick k (single support)."""
        (stance,) = STANCE[int(self.phase[min(k, self.n - 1)])]
        return "R" if stance == "L" else "L"

    def may_lift(self, k: int, loads: np.ndarray, x: np.ndarray) -> bool:
        """Whether the foot planned to lift after tick k is unloaded and the CoM's gravity
        projection is inside the stance sole (both measured)."""
        swing = self._swing_leg(k + 1)
        stance = "R" if swing == "L" else "L"
        if loads[LEGS.index(swing)] >= self.cfg.unload * self.weight:
            return False
        sole = self.sole_pos[stance][k] - self.support_centre[k]
        if not self.quasi_static[k]:  # x's ZMP is on the support plane, in Σ_S
            return self._inside(np.asarray(x)[_ZMP] - sole[:2], self.cfg.com_margin)
        # x's CoM is in the support frame Σ_S: support-centre origin, platform axes while flat.
        com = np.asarray(x)[_COM]
        r_sp = euler321_matrix(np.r_[np.asarray(x)[_FLIP], 0.0])  # Σ_S in the platform frame
        r_p = euler321_matrix(np.asarray(x)[_PLATFORM_ATTITUDE])
        down = (r_p @ r_sp).T @ np.array([0.0, 0.0, -1.0])  # gravity's direction in Σ_S
        if down[2] > -0.1:  # the support is nearly vertical: no projection to speak of
            return False
        ground = com - (com[2] / down[2]) * down
        return self._inside(ground[:2] - sole[:2], self.cfg.com_margin)


def contact_gate(
    targets: MotionTargets, params: RobotParams, config: GateConfig | None = None
) -> ContactGate:
    """The gate of one episode's motion targets, with the robot's sole and weight."""
    arr = targets.motion.arrays
    double = np.array([len(STANCE[int(p)]) == 2 for p in targets.phase])
    ref = {leg: targets.sole_pos[leg] for leg in LEGS}
    ref_leg = np.where(targets.ref == "L", 0, 1)
    centre = np.where(
        double[:, None],
        0.5 * (ref["L"] + ref["R"]),
        np.where(ref_leg[:, None] == 0, ref["L"], ref["R"]),
    )
    return ContactGate(
        targets.phase,
        ref,
        centre,
        targets.com,
        params.sole_length / 2,
        params.sole_width / 2,
        params.weight,
        arr.dt,
        config,
    )
