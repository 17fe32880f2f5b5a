"""The batch runner: retry once then report, journal and resume, bounded in flight."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gss.studies.runner import Task, other_settings_note, read_journal, run_tasks

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
import flaky_task  # noqa: E402


def _tasks(tmp_path, modes):
    return [Task(f"t{i}", (m, str(tmp_path / f"t{i}.marker"))) for i, m in enumerate(modes)]


def test_a_raising_episode_is_retried_then_reported(tmp_path):
    tasks = _tasks(tmp_path, ["ok", "once", "always", "ok"])
    out = {r["key"]: r for r in run_tasks(tasks, flaky_task.run, workers=2, in_flight=2)}
    assert set(out) == {"t0", "t1", "t2", "t3"}  # nothing dropped
    assert out["t1"]["ok"] and out["t1"]["attempts"] == 2  # retried once and then fine
    assert not out["t2"]["ok"] and out["t2"]["attempts"] == 2
    assert "always raises" in out["t2"]["error"] and "RuntimeError" in out["t2"]["traceback"]


def test_a_submit_to_a_pool_a_worker_just_broke_fails_like_the_tasks_in_flight(tmp_path):
    """A worker can die between two waits; the next submit then finds the pool broken. It must
    hand back a failed handle, not raise out of the run (seen once in CI as a flaky failure of
    the test below)."""
    from concurrent.futures.process import BrokenProcessPool

    from gss.studies.runner import _LocalPool

    pool = _LocalPool(1)
    try:
        crashed = pool.submit(flaky_task.run, ("crash", str(tmp_path / "c.marker")))
        with pytest.raises(BrokenProcessPool):
            pool.result(pool.wait([crashed])[0])
        late = pool.submit(flaky_task.run, ("ok", str(tmp_path / "o.marker")))
        assert pool.wait([late]) == [late]
        with pytest.raises(BrokenProcessPool):
            pool.result(late)
        pool.restart()
        assert pool.result(pool.submit(flaky_task.run, ("ok", str(tmp_path / "o.marker"))))["ok"]
    finally:
        pool.close()


def test_a_worker_that_dies_costs_its_episode_not_the_run(tmp_path):
    journal = tmp_path / "journal.jsonl"
    tasks = _tasks(tmp_path, ["ok", "crash", "ok", "ok", "once", "ok"])
    out = {r["key"]: r for r in run_tasks(tasks, flaky_task.run, workers=2, journal=journal)}
    assert set(out) == {t.key for t in tasks}  # nothing dropped, the run went on
    assert not out["t1"]["ok"] and "worker died" in out["t1"]["error"]
    assert out["t1"]["attempts"] == 2  # retried once, like an episode that raised
    assert all(out[k]["ok"] for k in ("t0", "t2", "t3", "t4", "t5"))
    lines = [json.loads(s)["key"] for s in journal.read_text().splitlines()]
    assert sorted(lines) == sorted(out)  # each journalled once, the crash too


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_run_takes_its_workers_with_it(tmp_path):
    """SIGKILL runs no clean-up in the parent; its pool workers must still end, not go on."""
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); import flaky_task\n"
        "from gss.studies.runner import Task, run_tasks\n"
        "list(run_tasks([Task(str(i), sys.argv[2]) for i in range(2)], flaky_task.sleep, 2))\n"
    )
    helpers = str(Path(__file__).parent / "helpers")
    # (its resource tracker warns of the semaphores a killed parent leaves: expected here)
    run = subprocess.Popen(
        [sys.executable, "-c", script, helpers, str(tmp_path)], stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("*.pid"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(p.stem) for p in tmp_path.glob("*.pid")]
        assert len(workers) == 2, "the workers did not start"
    finally:
        run.kill()
        run.wait()
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers)


def _alive(pid: int) -> bool:
    """Whether a process of ours is still running (a zombie counts as ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def test_an_interrupted_run_resumes_without_redoing_finished_episodes(tmp_path):
    journal = tmp_path / "journal.jsonl"
    tasks = _tasks(tmp_path, ["ok"] * 6)
    it = run_tasks(tasks, flaky_task.run, workers=1, journal=journal, in_flight=1)
    first = [next(it), next(it)]
    it.close()  # interrupted: the pool shuts down, the journal holds what finished
    finished = set(read_journal(journal))
    assert {r["key"] for r in first} <= finished and len(finished) < 6
    with journal.open("a") as fh:
        fh.write('{"key": "t5", "ok": tr')  # a half-written line from a killed run
    again = list(run_tasks(tasks, flaky_task.run, workers=2, journal=journal))
    assert sorted(r["key"] for r in again) == [t.key for t in tasks]
    assert {r["key"] for r in again if r["resumed"]} == finished
    for t in tasks:  # every episode ran exactly once over both runs
        assert (tmp_path / f"{t.key}.runs").read_text() == "x"


def test_results_of_other_settings_in_a_journal_are_named_and_kept(tmp_path):
    journal = tmp_path / "journal.jsonl"
    rows = [{"key": k, "ok": True, "result": {}} for k in ("a|1", "b|1", "b|2")]
    journal.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert other_settings_note(journal, [Task("b|1", 0), Task("b|2", 0)]).startswith(
        f"{journal} also holds 1 episode run with other settings: kept"
    )
    assert "holds 2 episodes" in other_settings_note(journal, [Task("a|1", 0)])
    assert other_settings_note(journal, [Task(r["key"], 0) for r in rows]) is None
    assert other_settings_note(tmp_path / "none.jsonl", [Task("a|1", 0)]) is None
    assert len(read_journal(journal)) == 3


def test_duplicate_keys_are_refused():
    with pytest.raises(ValueError, match="unique"):
        list(run_tasks([Task("a", 1), Task("a", 2)], flaky_task.run))


@pytest.mark.long
def test_local_pool_and_ray_give_the_same_episode_results(tmp_path, monkeypatch):
    """Same seeds, same per-episode results, on the pool and on a local 2-CPU Ray instance."""
    ray = pytest.importorskip("ray")
    from gss.episode.spec import EpisodeSpec
    from gss.studies.evaluate import _run_one

    specs = [
        EpisodeSpec("table9-row3", 40 + i, 0.6, "platform", controller=c)
        for i in range(2)
        for c in ("TB2", "fixed")
    ]
    tasks = [Task(f"{s.controller}-{s.seed}", s) for s in specs]

    def strip(recs):
        return {r["key"]: {k: v for k, v in r["result"].items() if k != "wall_s"} for r in recs}

    local = strip(run_tasks(tasks, _run_one, workers=2))
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
        configure_logging=False,
    )
    try:
        on_ray = strip(run_tasks(tasks, _run_one, address="local"))
    finally:
        ray.shutdown()
    assert on_ray == local
