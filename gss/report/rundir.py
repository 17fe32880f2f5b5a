"""Read a `gss verify` run directory for the report, tolerating missing and damaged parts.

A verification run is hours of compute: one bad file must cost one warning, not the report.
Everything unreadable becomes a `problems` line naming the file; nothing is dropped silently.
Traces are indexed in one pass (meta only) and re-read on demand, because a run's traces do
not fit in memory together.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gss.studies.traces import Trace, load_trace

PARTS = ("simulation", "experiment")
WINDOW_COLUMNS = (
    "controller",
    "motion",
    "preset",
    "impact",
    "seed",
    "window",
    "t0",
    "t1",
    "stable",
    "theta_p1",
    "theta_p2",
    "dtheta_p1",
    "dtheta_p2",
)
_FLOATS = ("t0", "t1", "theta_p1", "theta_p2", "dtheta_p1", "dtheta_p2")
_SEED = re.compile(r"episode_(\d+)\.npz$")


def is_gss(controller: str) -> bool:
    """The learned stabilizer, also as 'gss:MODEL.npz?options'."""
    return controller.startswith("gss")


@dataclass(frozen=True)
class EpisodeRef:
    """One episode of the run: where its trace (and recording, if any) is, and its outcome."""

    part: str
    controller: str
    motion: str
    impact: str
    seed: int
    preset: str = ""
    success: bool = True
    failure_time: float = math.nan
    trace_path: Path | None = None
    recording: Path | None = None

    @property
    def label(self) -> str:
        imp = "no impact" if self.impact == "none" else f"{self.impact} impact"
        return f"{self.part}: {self.motion}, {imp}, {self.controller}, seed {self.seed}"

    @classmethod
    def from_trace(cls, trace: Trace, part: str = "simulation", **kw: Any) -> EpisodeRef:
        m = trace.meta
        return cls(
            part=part,
            controller=str(m.get("controller", "?")),
            motion=str(m.get("motion", "?")),
            impact=str(m.get("impact") or "none"),
            seed=int(m.get("seed", -1)),
            preset=str(m.get("preset", "")),
            success=bool(m.get("success", True)),
            failure_time=trace.failure_time,
            **kw,
        )


@dataclass
class Part:
    """The simulation or the experiment half of the run."""

    name: str
    root: Path
    summary: dict | None = None
    episodes: list[dict] | None = None  # episodes.csv rows
    windows: list[dict] | None = None  # windows.csv rows, typed
    refs: list[EpisodeRef] = field(default_factory=list)

    @property
    def present(self) -> bool:
        return self.root.is_dir()


@dataclass
class RunDir:
    root: Path
    verify: dict | None
    parts: dict[str, Part]
    problems: list[str]
    _cache: dict[Path, Trace] = field(default_factory=dict, repr=False)

    def rel(self, path: Path) -> str:
        try:
            return str(path.relative_to(self.root))
        except ValueError:
            return str(path)

    def unreadable(self, err: Exception) -> None:
        """A trace that cannot be read: named (relative to the run) and skipped."""
        self.problems.append(f"{str(err).replace(f'{self.root}/', '')} — skipped")

    def refs(self, part: str | None = None) -> list[EpisodeRef]:
        names = PARTS if part is None else (part,)
        return [r for n in names for r in self.parts[n].refs]

    def trace(self, ref: EpisodeRef, keep: bool = True) -> Trace | None:
        """The trace of `ref` (None, with a problem noted, if it cannot be read now)."""
        if ref.trace_path is None:
            return None
        if ref.trace_path in self._cache:
            return self._cache[ref.trace_path]
        try:
            tr = load_trace(ref.trace_path)
        except ValueError as err:
            self.unreadable(err)
            return None
        if keep:
            self._cache[ref.trace_path] = tr
        return tr

    def traces(self, refs: Iterable[EpisodeRef], keep: bool = False) -> list[tuple]:
        """(ref, trace) for every readable trace among `refs`."""
        out = []
        for r in refs:
            tr = self.trace(r, keep=keep)
            if tr is not None:
                out.append((r, tr))
        return out


def load_run(
    root: str | Path, progress: Callable[[Iterable, int, str], Iterable] | None = None
) -> RunDir:
    """Index a run directory; `progress(iterable, total, desc)` may wrap the trace pass."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no run directory {root}")
    _check_is_verify_run(root)
    problems: list[str] = []
    verify = _read_json(root / "verify.json", root, problems, "the run's parameters are unknown")
    run = RunDir(root, verify, {}, problems)
    listed = _listed_recordings(run)
    for name in PARTS:
        part = Part(name, root / name)
        run.parts[name] = part
        if not part.present:
            problems.append(f"{name}/ is missing: the report has no {name} tables or figures")
            continue
        part.summary = _read_summary(part.root / "summary.json", run)
        part.episodes = _read_csv(part.root / "episodes.csv", run, ("controller", "seed"))
        part.windows = (
            _read_windows(part.root / "windows.csv", run) if name == "experiment" else None
        )
        part.refs = _index_traces(part, run, listed, progress)
        _check_inventory(part, run)
    return run


def _check_is_verify_run(root: Path) -> None:
    """A folder with neither part nor verify.json would give a report of empty sections whose
    problem list says "None": refuse it, and say what it looks like instead."""
    if (root / "verify.json").exists() or any((root / name).is_dir() for name in PARTS):
        return
    what = "an empty folder" if not any(root.iterdir()) else "not a `gss verify` run"
    if (root / "headroom.csv").exists():
        what = (
            "a `gss headroom` output (a verify run's report takes one in from RUN_DIR/headroom*/)"
        )
    elif (root / "ranking.csv").exists():
        what = "a `gss check-ranking` output"
    elif (root / "summary.json").exists() and (root / "episodes.csv").exists():
        what = "a `gss evaluate` output"
    raise ValueError(
        f"{root} is {what}: no verify.json, simulation/ or experiment/ "
        "(gss report reads the folder `gss verify --out` wrote)"
    )


def _read_json(path: Path, root: Path, problems: list[str], consequence: str) -> dict | None:
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        problems.append(f"{path.relative_to(root)}: not readable JSON ({err}); {consequence}")
        return None
    if not isinstance(data, dict):
        problems.append(f"{path.relative_to(root)}: not a JSON object; {consequence}")
        return None
    return data


def _read_summary(path: Path, run: RunDir) -> dict | None:
    data = _read_json(path, run.root, run.problems, "its success table is skipped")
    if data is None:
        return None
    need = ("controller", "motion", "preset", "impact", "applies", "episodes", "successes")
    cells = data.get("cells")
    if not isinstance(cells, list) or not all(
        isinstance(c, dict) and all(k in c for k in need) for c in cells
    ):
        run.problems.append(
            f"{run.rel(path)}: no 'cells' list in the evaluate format; its success table is skipped"
        )
        return None
    if not isinstance(data.get("oracle", []), list):
        run.problems.append(f"{run.rel(path)}: 'oracle' is not a list; oracle rows skipped")
        data["oracle"] = []
    return data


def _read_csv(path: Path, run: RunDir, need: tuple[str, ...]) -> list[dict] | None:
    if not path.exists():
        return None
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            missing = [c for c in need if c not in (reader.fieldnames or [])]
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        run.problems.append(f"{run.rel(path)}: not a readable CSV ({err}); skipped")
        return None
    if missing:
        run.problems.append(f"{run.rel(path)}: lacks columns {', '.join(missing)}; skipped")
        return None
    return rows


def _read_windows(path: Path, run: RunDir) -> list[dict] | None:
    rows = _read_csv(path, run, WINDOW_COLUMNS)
    if rows is None:
        return None
    out, bad = [], []
    for line, r in enumerate(rows, start=2):
        try:
            typed = {**r, **{k: float(r[k]) for k in _FLOATS}}
            typed["seed"], typed["window"] = int(r["seed"]), int(r["window"])
            stable = str(r["stable"]).strip().lower()
            if stable not in ("true", "false", "1", "0"):
                raise ValueError(f"stable={r['stable']!r}")
            typed["stable"] = stable in ("true", "1")
        except (TypeError, ValueError) as err:
            bad.append(f"line {line} ({err})")
            continue
        out.append(typed)
    if bad:
        run.problems.append(
            f"{run.rel(path)}: {len(bad)} unreadable rows skipped: {'; '.join(bad[:5])}"
            + (" …" if len(bad) > 5 else "")
        )
    return out


def _listed_recordings(run: RunDir) -> set[Path]:
    listed = set()
    for rel in (run.verify or {}).get("recorded") or []:
        path = run.root / str(rel)
        if path.exists():
            listed.add(path)
        else:
            run.problems.append(f"{rel}: listed in verify.json 'recorded' but missing")
    return listed


def _index_traces(part: Part, run: RunDir, listed: set[Path], progress) -> list[EpisodeRef]:
    tdir, rdir = part.root / "traces", part.root / "recordings"
    files = sorted(tdir.rglob("episode_*.npz")) if tdir.is_dir() else []
    unfinished = [p for p in files if p.name.endswith(".tmp.npz")]
    files = [p for p in files if not p.name.endswith(".tmp.npz")]
    for p in unfinished:
        run.problems.append(f"{run.rel(p)}: an unfinished trace (its writer stopped); skipped")
    recordings = set(rdir.rglob("*.rrd")) if rdir.is_dir() else set()
    refs = []
    it = progress(files, len(files), f"{part.name} traces") if progress else files
    for path in it:
        try:
            trace = load_trace(path)
        except ValueError as err:
            run.unreadable(err)
            continue
        rec = rdir / path.relative_to(tdir).with_suffix(".rrd")
        rec = rec if rec in recordings or rec in listed else None
        ref = EpisodeRef.from_trace(trace, part.name, trace_path=path, recording=rec)
        m = _SEED.search(path.name)
        if m and int(m.group(1)) != ref.seed:
            run.problems.append(f"{run.rel(path)}: its meta says seed {ref.seed}")
        refs.append(ref)
    return refs


def _check_inventory(part: Part, run: RunDir) -> None:
    """Episodes in episodes.csv without a trace are named, so no figure hides them; traces
    without a row (e.g. left by an interrupted larger rerun) are named and left out."""
    if part.episodes is None:
        return
    have = {(r.controller, r.motion, r.impact, r.seed) for r in part.refs}
    errors, missing, listed = [], [], set()
    for row in part.episodes:
        try:
            key = (row["controller"], row["motion"], row.get("impact") or "none", int(row["seed"]))
        except (KeyError, TypeError, ValueError):
            continue
        listed.add(key)
        if str(row.get("failure_reason", "")).startswith("error"):
            errors.append(key)
        elif key not in have:
            missing.append(key)
    orphans = [r for r in part.refs if (r.controller, r.motion, r.impact, r.seed) not in listed]
    if orphans:
        part.refs = [r for r in part.refs if r not in orphans]
        names = "; ".join(
            f"{r.controller} {r.motion} {r.impact} seed {r.seed}" for r in orphans[:5]
        )
        run.problems.append(
            f"{part.name}/traces: {len(orphans)} traces have no row in episodes.csv (left out of "
            f"the figures): {names}" + (" …" if len(orphans) > 5 else "")
        )
    for what, keys in (("ended in an error (no trace)", errors), ("have no trace", missing)):
        if keys:
            names = "; ".join(f"{c} {m} {i} seed {s}" for c, m, i, s in keys[:5])
            run.problems.append(
                f"{part.name}/episodes.csv: {len(keys)} episodes {what}: {names}"
                + (" …" if len(keys) > 5 else "")
            )
