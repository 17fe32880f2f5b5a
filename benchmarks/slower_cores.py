"""A slower machine on this one: a real-time duty-cycle load on every core.

``SlowerCores(factor)`` starts one process per core that runs at SCHED_FIFO priority
``LOAD_PRIORITY``, above any node's (``run.rt_priority``), and keeps its core busy for
(1 - 1/factor) of every ``period`` seconds, sleeping the rest. Everything else then gets
1/factor of each core, in slices of ``period / factor`` seconds: roughly a machine `factor`
times slower whose threads also stall for ``period`` (1 - 1/factor) at a time. It is an
emulation, not that machine (caches and memory are this one's), so benchmarks print the bare
plant's rate under it beside every figure; compare that with the machine you mean.

Used by ``benchmarks/cosim_bench.py --slower F``. Needs the right to set SCHED_FIFO (root or
CAP_SYS_NICE); without it, it refuses with one line. The load ends with the benchmark: each load
process checks its parent every period and gets SIGTERM when the parent dies (gss.parent_death),
and the kernel caps real-time tasks below the whole CPU (sched_rt_runtime_us), so the machine
stays usable even if something goes wrong.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time

from gss.parent_death import die_with_parent

PERIOD_S = 0.001  # s of one busy + idle cycle (3 ms gave stalls a slower CPU does not have)
LOAD_PRIORITY = 90  # SCHED_FIFO, above the nodes' real-time priority: the load is the slow CPU


def _load(core: int, busy_s: float, period_s: float, parent: int, ready) -> None:
    die_with_parent()
    os.sched_setaffinity(0, {core})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(LOAD_PRIORITY))
    except PermissionError:
        ready.put("no permission to set SCHED_FIFO (run as root or with CAP_SYS_NICE)")
        return
    ready.put("")
    clock = time.perf_counter
    next_start = clock()
    while os.getppid() == parent:
        end_busy = next_start + busy_s
        while clock() < end_busy:
            pass
        next_start += period_s
        pause = next_start - clock()
        if pause > 0:
            time.sleep(pause)
        else:  # (fell behind: start the next cycle now)
            next_start = clock()


class SlowerCores:
    """Context manager: this machine's cores `factor` times slower for what runs inside it."""

    def __init__(self, factor: float, period_s: float = PERIOD_S) -> None:
        if not factor >= 1.0:
            raise SystemExit(f"--slower must be >= 1, got {factor}")
        self.factor = factor
        self.busy_s = period_s * (1.0 - 1.0 / factor)
        self.period_s = period_s
        self.cores = sorted(os.sched_getaffinity(0))
        self._procs: list[mp.Process] = []

    def __enter__(self) -> SlowerCores:
        if self.factor == 1.0:
            return self
        ctx = mp.get_context("spawn")
        ready = ctx.Queue()
        for core in self.cores:
            p = ctx.Process(
                target=_load,
                args=(core, self.busy_s, self.period_s, os.getpid(), ready),
                daemon=True,
            )
            p.start()
            self._procs.append(p)
        errors = [ready.get(timeout=30) for _ in self._procs]
        if any(errors):
            self.__exit__()
            raise SystemExit(f"--slower: {next(e for e in errors if e)}")
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self._procs:
            p.terminate()
        for p in self._procs:
            p.join(timeout=5)
        self._procs.clear()

    def describe(self) -> str:
        if self.factor == 1.0:
            return "this machine as it is"
        busy, idle = self.busy_s * 1e3, (self.period_s - self.busy_s) * 1e3
        return (
            f"each of {len(self.cores)} cores {self.factor:g}x slower (a SCHED_FIFO load busy "
            f"{busy:.2f} ms, idle {idle:.2f} ms of every {self.period_s * 1e3:.0f} ms)"
        )
