"""Scheduling hints for the node processes: who gets the cores when the machine is short of them.

On two cores the plant (pybullet, most of a core) and the stabilizer share the machine with the
recorder, the platform and the launcher. The recorder is never on the control path (its queue
absorbs any delay) but writes the recording in bursts once per flush interval; at equal priority
those bursts took a core from the plant or the stabilizer and made commands late in clusters,
one per second (docs/timing.md). So the recorder runs at a lower priority. The plant and the
stabilizer also each keep a core of their own when there are two or more (`run.pin_cores`, in
real time and in lock-step alike), so neither waits for the other to be scheduled and the
plant's step is not moved or cut into by the smaller processes. In real time the two also run
at a real-time priority (SCHED_FIFO, `run.rt_priority`), so a loaded or slower machine's other
work waits for them, as on a robot's computer. Every hint is best effort: where the OS refuses
one, the node runs without it and says so once in its log.
"""

from __future__ import annotations

import gc
import logging
import os
import sys

log = logging.getLogger(__name__)

NICENESS = {"recorder": 10, "platform": 0, "plant": 0, "stabilizer": 0}
CORE_OF = {"plant": 0, "stabilizer": 1}  # index into the cores this process may use
# The recorder's writer thread holds the GIL for tens of ms while it writes a block; at Python's
# default 5 ms switch interval each message callback waited that long in turn, Zenoh's receive
# path backed up and the publishers (plant, stabilizer) blocked.
SWITCH_INTERVAL_S = {"recorder": 0.0002}


def apply_hints(name: str, pin_cores: bool, rt_priority: int = 0) -> list[str]:
    """Apply the hints for node `name` (`pin_cores`: the plant's and the stabilizer's core of
    their own; `rt_priority` > 0: their SCHED_FIFO priority); returns what was applied, for its
    log. Call it before the node starts threads: they inherit the affinity and the policy."""
    done: list[str] = []
    if name in SWITCH_INTERVAL_S:
        sys.setswitchinterval(SWITCH_INTERVAL_S[name])
        done.append(f"GIL switch every {SWITCH_INTERVAL_S[name] * 1e3:g} ms")
    nice = NICENESS.get(name, 0)
    if nice:
        try:
            os.nice(nice)
            done.append(f"nice +{nice}")
        except OSError as err:
            log.info("%s: priority left as it is (%s)", name, err)
        if _autogroup_nice(nice):
            done.append(f"autogroup nice +{nice}")
    if pin_cores and name in CORE_OF and hasattr(os, "sched_getaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        if len(cores) >= 2:
            core = cores[CORE_OF[name] % len(cores)]
            try:
                os.sched_setaffinity(0, {core})
                done.append(f"core {core}")
            except OSError as err:
                log.info("%s: not pinned to a core (%s)", name, err)
    if rt_priority and name in CORE_OF and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
            done.append(f"SCHED_FIFO {rt_priority}")
        except OSError as err:  # (no permission: the normal scheduler, as without the hint)
            log.info("%s: no real-time priority (%s)", name, err)
    return done


def _autogroup_nice(nice: int) -> bool:
    """Lower this process's autogroup too. Linux with autogroup scheduling (the default on
    desktops) shares the CPU between sessions before nice values count, and every node runs
    in its own session: a plain nice did nothing there (measured, docs/timing.md)."""
    path = "/proc/self/autogroup"
    try:
        with open(path) as f:
            current = int(f.read().rsplit("nice", 1)[1])
        with open(path, "w") as f:
            f.write(str(max(current, nice)))
        return True
    except (OSError, ValueError, IndexError):
        return False  # no autogroups here (or not allowed): the plain nice is all there is


def freeze_heap() -> None:
    """Move everything built at start-up (models, pybullet, pinocchio, Zenoh) out of the
    collector's reach: a full collection over it paused a node for about 30 ms in real time,
    six ticks of held commands (docs/timing.md). Later garbage is still collected."""
    gc.collect()
    gc.freeze()
