"""One episode runner for the batch commands (`gss generate`, `gss evaluate`): a local pool.

Episodes are independent and each worker writes its own files and returns only a small dict.
The runner keeps a bounded number in flight (memory stays flat for 10⁴ episodes), retries an
episode that raised once and then reports it as failed with its error (never dropped), and
journals every finished result to a JSON-lines file so an interrupted run resumes where it
stopped without redoing finished episodes. Progress shows episodes/s and the time left.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

RETRIES = 1


@dataclass(frozen=True)
class Task:
    key: str  # unique within a run: the journal's record of it
    arg: Any  # passed to the run function (must pickle: a dataclass of plain fields)


def _call(fn: Callable[[Any], dict], arg: Any) -> dict:
    try:
        return {"ok": True, "result": fn(arg)}
    except Exception as exc:  # reported by the parent, with the worker's traceback
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=8)}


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


def run_tasks(
    tasks: Sequence[Task],
    fn: Callable[[Any], dict],
    workers: int | None = None,
    journal: Path | None = None,
    desc: str = "episodes",
    in_flight: int | None = None,
) -> Iterator[dict]:
    """Yield {"key", "ok", "result" | "error", "attempts", "resumed"} for every task.

    Tasks already in the journal are yielded first (``resumed`` True) and not run again.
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
    workers = max(1, workers or os.cpu_count() or 1)
    limit = max(1, in_flight or 2 * workers)
    if journal is not None:
        journal.parent.mkdir(parents=True, exist_ok=True)
    ctx = mp.get_context("spawn")
    pending = list(reversed(todo))
    attempts: dict[str, int] = {}
    running: dict[Future, Task] = {}
    fh = journal.open("a") if journal is not None else None
    try:
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool, tqdm(
            total=len(tasks), initial=len(tasks) - len(todo), unit="ep", desc=desc
        ) as bar:
            while pending or running:
                while pending and len(running) < limit:
                    t = pending.pop()
                    attempts[t.key] = attempts.get(t.key, 0) + 1
                    running[pool.submit(_call, fn, t.arg)] = t
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    t = running.pop(fut)
                    try:
                        out = fut.result()
                    except Exception as exc:  # the worker process itself died
                        out = {"ok": False, "error": f"worker died: {exc}"}
                    if not out["ok"] and attempts[t.key] <= RETRIES:
                        pending.append(t)  # once more, then it is reported
                        continue
                    rec = {"key": t.key, **out, "attempts": attempts[t.key]}
                    if fh is not None:
                        fh.write(json.dumps(rec) + "\n")
                        fh.flush()
                    bar.update(1)
                    yield {**rec, "resumed": False}
    finally:
        if fh is not None:
            fh.close()
