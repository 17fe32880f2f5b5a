"""One episode runner for the batch commands (`gss generate`, `gss evaluate`).

A local process pool by default; Ray tasks when an address is given (`--address` or
`RAY_ADDRESS`; `pip install '.[cluster]'`). Ray is never started bare: the runner connects to
the given cluster, or uses a Ray instance the caller already started (tests start a local one).
Episodes are independent and each worker writes its own files and returns only a small dict.
The runner keeps a bounded number in flight (memory stays flat for 10⁴ episodes), retries an
episode that raised once and then reports it as failed with its error (never dropped), and
journals every finished result to a JSON-lines file so an interrupted run resumes where it
stopped without redoing finished episodes. A worker process that dies (a segfault in the
physics, the OOM killer) breaks a local pool: the pool is started afresh and the episodes that
were in flight are rerun one at a time, so a crash is charged only to the episode that crashes
alone (retried once, then reported), never to the others or to the run. A run that is killed
takes its workers with it (Linux), so no orphaned episode goes on using the cores. Progress shows
episodes/s and the time left.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gss.parent_death import die_with_parent

RETRIES = 1
DIED = "worker died: the process running this episode ended abruptly (twice, alone)"


@dataclass(frozen=True)
class Task:
    key: str  # unique within a run: the journal's record of it
    arg: Any  # passed to the run function (must pickle: a dataclass of plain fields)


def _call(fn: Callable[[Any], dict], arg: Any) -> dict:
    try:
        return {"ok": True, "result": fn(arg)}
    except Exception as exc:  # reported by the parent, with the worker's traceback
        return {
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=8),
        }


def read_journal(path: Path | None) -> dict[str, dict]:
    """Finished results by task key; a half-written last line (a killed run) is ignored."""
    done: dict[str, dict] = {}
    if path is None or not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            done[rec["key"]] = rec
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


def other_settings_note(journal: Path, tasks: Sequence[Task]) -> str | None:
    """A line saying the journal also holds results run with other settings (a study that
    shared the folder: kept, not in this report), or None."""
    others = len(read_journal(journal).keys() - {t.key for t in tasks})
    if not others:
        return None
    return (
        f"{journal} also holds {others} episode{'s' * (others != 1)} run with other settings: "
        "kept; their command, run again, writes their report back"
    )


def ray_address(address: str | None) -> str | None:
    """The cluster to use: `address`, else RAY_ADDRESS, else None (the local pool)."""
    return address or os.environ.get("RAY_ADDRESS") or None


def _die_with_parent(parent: int) -> None:
    """Pool worker start-up: end when the run that started it ends, however it ends.

    Without this, a run stopped by SIGTERM or SIGKILL would leave its workers going on with
    their episodes as orphans. Where the kernel cannot do it, workers end with their last
    episode.
    """
    if die_with_parent() and os.getppid() != parent:  # it died before the request took effect
        os._exit(1)


class _LocalPool:
    """submit/wait over a spawn process pool whose workers end with the run."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool = self._start()

    def _start(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            self.workers,
            mp_context=mp.get_context("spawn"),
            initializer=_die_with_parent,
            initargs=(os.getpid(),),
        )

    def restart(self) -> None:
        """A fresh pool after a worker died (a broken pool accepts no more work)."""
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = self._start()

    def submit(self, fn, arg):
        """A handle on fn(arg); if a worker died since the last wait, the pool is broken and
        the handle fails as the tasks in flight do (BrokenProcessPool), so the run sorts it
        out with them instead of ending."""
        try:
            return self.pool.submit(_call, fn, arg)
        except BrokenProcessPool as err:
            failed: Future = Future()
            failed.set_exception(err)
            return failed

    def wait(self, handles):
        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, handle) -> dict:
        return handle.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _RayPool:
    """submit/wait over Ray tasks (one CPU each)."""

    def __init__(self, address: str) -> None:
        try:
            import ray
        except ImportError:
            raise ValueError(
                "a Ray address was given but Ray is not installed: pip install '.[cluster]'"
            ) from None
        self.ray = ray
        if not ray.is_initialized():
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_call)

    @property
    def cpus(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def submit(self, fn, arg):
        return self.remote.remote(fn, arg)

    def wait(self, handles):
        done, _ = self.ray.wait(list(handles), num_returns=1)
        return done

    def result(self, handle) -> dict:
        return self.ray.get(handle)

    def restart(self) -> None:
        pass  # Ray reports a dead worker per task; nothing is broken for the others

    def close(self) -> None:
        pass  # the cluster is not ours to stop


def run_tasks(
    tasks: Sequence[Task],
    fn: Callable[[Any], dict],
    workers: int | None = None,
    journal: Path | None = None,
    desc: str = "episodes",
    in_flight: int | None = None,
    address: str | None = None,
) -> Iterator[dict]:
    """Yield {"key", "ok", "result" | "error", "attempts", "resumed"} for every task.

    Tasks already in the journal are yielded first (``resumed`` True) and not run again.
    With a Ray `address` (or RAY_ADDRESS) the episodes run as Ray tasks, at most about two per
    cluster CPU in flight.
    """
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("task keys must be unique")
    done = read_journal(journal)
    todo = [t for t in tasks if t.key not in done]
    for t in tasks:
        if t.key in done:
            yield {**done[t.key], "resumed": True}
    if not todo:
        return
    cluster = ray_address(address)
    if cluster is not None:
        pool: _LocalPool | _RayPool = _RayPool(cluster)
        workers = pool.cpus
    else:
        workers = max(1, workers or os.cpu_count() or 1)
        pool = _LocalPool(workers)
    limit = max(1, in_flight or 2 * workers)
    if journal is not None:
        journal.parent.mkdir(parents=True, exist_ok=True)
    pending = list(reversed(todo))
    solo: list[Task] = []  # in flight when a pool broke: rerun alone, so a crash names its task
    attempts: dict[str, int] = {}
    running: dict[Any, Task] = {}
    fh = journal.open("a") if journal is not None else None

    def finish(t: Task, out: dict):
        rec = {"key": t.key, **out, "attempts": attempts[t.key]}
        if fh is not None:
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
        bar.update(1)
        return {**rec, "resumed": False}

    try:
        with tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="ep", desc=desc) as bar:
            alone = False  # a task from `solo` is running and nothing else is
            while pending or running or solo:
                if not running:
                    alone = bool(solo)
                    if alone:
                        t = solo.pop()
                        attempts[t.key] = attempts.get(t.key, 0) + 1
                        running[pool.submit(fn, t.arg)] = t
                while not alone and pending and len(running) < limit:
                    t = pending.pop()
                    attempts[t.key] = attempts.get(t.key, 0) + 1
                    running[pool.submit(fn, t.arg)] = t
                broken = False
                for handle in pool.wait(running):
                    t = running.pop(handle)
                    try:
                        out = pool.result(handle)
                    except BrokenProcessPool:  # some worker of the pool died
                        broken = True
                        running[handle] = t  # sorted out below with the rest in flight
                        continue
                    except Exception as exc:  # the worker process itself died (Ray)
                        out = {"ok": False, "error": f"worker died: {exc!r}"}
                    if not out["ok"] and attempts[t.key] <= RETRIES:
                        pending.append(t)  # once more, then it is reported
                        continue
                    yield finish(t, out)
                if broken:
                    for t in running.values():
                        if not alone:  # one of several died: not proven guilty, no attempt
                            attempts[t.key] -= 1
                            solo.append(t)
                        elif attempts[t.key] <= RETRIES:
                            solo.append(t)  # it died alone: that was one attempt
                        else:
                            yield finish(t, {"ok": False, "error": DIED})
                    running.clear()
                    pool.restart()
    finally:
        pool.close()
        if fh is not None:
            fh.close()
