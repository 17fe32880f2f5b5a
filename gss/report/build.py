"""`gss report`: one Markdown report of a verification run, with PNG figures and rerun views.

Every section is built on its own: a missing part of the run is said in its section, and a
section that fails is reported as a problem while the others are still written.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gss.report import charts, figures, maps, tables
from gss.report.common import FigureResult
from gss.report.rundir import PARTS, EpisodeRef, RunDir, is_gss, load_run
from gss.report.select import map_source, motions_of, pick
from gss.report.views import write_view

log = logging.getLogger(__name__)
FIG_ZMP = {"simulation": "11", "experiment": "19"}
MAX_LISTED = 20  # source episodes named under a figure


@dataclass
class Report:
    path: Path
    figures: dict[str, FigureResult] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    sections: dict[str, str] = field(default_factory=dict)
    tables: dict[str, Any] = field(default_factory=dict)  # the data behind the Markdown tables


class _Builder:
    def __init__(self, run: RunDir, out: Path, episodes_per_motion: int) -> None:
        self.run, self.out, self.k = run, out, episodes_per_motion
        self.fig_dir, self.view_dir = out / "figures", out / "views"
        self.report = Report(out / "report.md", problems=run.problems)

    # ------------------------------------------------------------------ helpers
    def link(self, path: Path) -> str:
        return os.path.relpath(path, self.out)

    def figure_md(self, fig: FigureResult, text: str = "") -> str:
        self.report.figures[fig.name] = fig
        write_view(fig, self.view_dir / f"{fig.name}.rrd", text)
        lines = [f"![{fig.title}]({self.link(fig.png)})", "", f"*{fig.caption}*", ""]
        if fig.episodes:
            lines.append("Episodes:")
            lines.append("")
            for e in fig.episodes[:MAX_LISTED]:
                rec = f" — `gss view {self.link(e.recording)}`" if e.recording else ""
                lines.append(f"- {e.label}{rec}")
            if len(fig.episodes) > MAX_LISTED:
                lines.append(f"- … {len(fig.episodes)} episodes in all")
            lines.append("")
        view = self.link(fig.view)
        lines.append(
            f"Rerun view of this figure (its plotted data): `gss view {view}` or `rerun {view}`"
        )
        return "\n".join(lines)

    def pairs(self, refs: Iterable[EpisodeRef]) -> list:
        return self.run.traces(refs, keep=True)

    def source_part(self) -> str | None:
        """The simulation part when it has traces, else the experiment part."""
        return next((p for p in PARTS if self.run.refs(p)), None)

    # ------------------------------------------------------------------ sections
    def table8(self) -> str:
        summ = self.run.parts["simulation"].summary
        if summ is None:
            return "*No readable simulation/summary.json: no simulation success table.*"
        rows = tables.table8_rows(summ)
        md = tables.table8_markdown(rows)
        self.report.tables["table8"] = rows
        fig = charts.table8_chart(rows, self.fig_dir)
        meta = (
            f"{summ.get('episodes_per_cell', '?')} episodes per cell, seeds from "
            f"{summ.get('seed', '?')}, {summ.get('duration', '?')} s each. Cells: successes/"
            "episodes, rate, [95% Wilson interval]; best (max) is over the Table 5 controllers."
        )
        parts = [meta, md, self.figure_md(fig, md)]
        paired = tables.paired_markdown(summ.get("paired") or [])
        if paired:
            parts += [
                "Paired on the same seeds (paired-bootstrap interval, exact McNemar):",
                paired,
            ]
        headrooms = []
        for path in sorted(self.run.root.glob("headroom*/summary.json")):
            try:
                h = json.loads(path.read_text())
                parts.append(tables.headroom_markdown(h))
            except (OSError, ValueError, KeyError, TypeError) as err:
                self.run.problems.append(f"{self.run.rel(path)} unreadable ({err}) — skipped")
            else:
                headrooms.append(h)
        rows = tables.comparison_rows(summ, headrooms)
        if rows:
            self.report.tables["comparison"] = rows
            parts += [
                "The comparison per cell: the learned stabilizer, the best Table 5 controller, "
                "the oracle (seeds some Table 5 controller stood on: it knows the future) and "
                "the ceiling of a switcher that chooses from the state (the improved policy of "
                "a `gss headroom --policy` run on the cell, on that run's seeds):",
                tables.comparison_markdown(rows),
            ]
        return "\n\n".join(parts)

    def falls(self) -> str:
        summ = self.run.parts["simulation"].summary
        cells = [c for c in (summ or {}).get("cells", []) if c.get("fall_phases")]
        if not cells:
            return "*No fall diagnosis in simulation/summary.json (no falls, or an older run).*"
        return self.figure_md(charts.falls_chart(cells, self.fig_dir))

    def table9(self) -> str:
        part = self.run.parts["experiment"]
        if not part.present:
            return "*No experiment part in this run.*"
        if part.summary is None and not part.windows:
            return "*Neither experiment/summary.json nor experiment/windows.csv is readable.*"
        exp = (self.run.verify or {}).get("experiment") or {}
        window = float(exp.get("window", 3.0))
        t9 = tables.table9(part.summary, part.windows)
        self.report.tables["table9"] = t9
        note = []
        if part.summary is None:
            note.append("*No readable experiment/summary.json: no episode counts.*")
        if part.windows is None:
            note.append("*No readable experiment/windows.csv: no window counts.*")
        return "\n\n".join([*note, tables.table9_markdown(t9, window)])

    def zmp(self, part: str) -> str:
        refs = self.run.refs(part)
        if not refs:
            return f"*No {part} traces.*"
        chosen = [
            r for m in motions_of(refs) for r in pick([q for q in refs if q.motion == m], self.k)
        ]
        fig = figures.zmp_figure(
            self.pairs(chosen),
            self.fig_dir,
            f"zmp_{part}",
            f"ZMP against the support zone — {part} (Fig. {FIG_ZMP[part]})",
        )
        return self.figure_md(fig)

    def joints(self) -> str:
        part = self.source_part()
        if part is None:
            return "*No traces.*"
        refs = self.run.refs(part)
        motion = next(
            m
            for m in ("stepping", "single", "double", *motions_of(refs))
            if any(r.motion == m for r in refs)
        )
        got = self.pairs(pick([r for r in refs if r.motion == motion], 1))
        if not got:
            return "*No readable trace for this figure.*"
        return self.figure_md(figures.joints_figure(got[0], self.fig_dir))

    def actions(self) -> str:
        part = self.source_part()
        if part is None:
            return "*No traces.*"
        refs = self.run.refs(part)
        chosen, missing = [], []
        for m in motions_of(refs):
            mine = [r for r in refs if r.motion == m and is_gss(r.controller)]
            if not mine:
                missing.append(m)
                mine = [r for r in refs if r.motion == m]
            chosen += pick(mine, 1, prefer_impact="platform")
        fig = figures.actions_figure(
            self.pairs(chosen), self.fig_dir, "actions", f"Action switching — {part} (Fig. 14/17)"
        )
        if missing:
            fig.caption += f" No gss episode for {', '.join(missing)}: another controller shown."
        return self.figure_md(fig)

    def success_map(self) -> str:
        part = self.source_part()
        if part is None:
            return "*No traces.*"
        refs, source = map_source(self.run.refs(part))
        got = self.run.traces(refs, keep=False)
        if not got:
            return "*No readable trace for this figure.*"
        fig = maps.success_map_figure(got, self.fig_dir, f"{part}, {source}")
        return self.figure_md(fig)

    def phase(self) -> str:
        part = self.run.parts["experiment"]
        if not part.present:
            return "*No experiment part in this run.*"
        if not part.windows:
            return "*No readable windows in experiment/windows.csv.*"
        rows = [w for w in part.windows if is_gss(w["controller"])]
        source = "experiment, gss"
        if not rows:
            rows = part.windows
            source = (
                f"experiment, no gss windows: {', '.join(sorted({w['controller'] for w in rows}))}"
            )
        fig = maps.phase_figure(rows, self.fig_dir, source)
        by_key = {
            (r.controller, r.motion, r.impact, r.seed): r for r in self.run.refs("experiment")
        }
        fig.episodes = list(
            dict.fromkeys(
                by_key[k]
                for w in rows
                if (k := (w["controller"], w["motion"], w["impact"], w["seed"])) in by_key
            )
        )
        return self.figure_md(fig)

    def features(self) -> str:
        from gss.learning.model import GssModel, default_model_path
        from gss.learning.stabilizer import parse_learned
        from gss.learning.train import table7

        path, how = None, ""
        named = (self.run.verify or {}).get("model")
        if named:
            path = Path(named)
            if not path.is_absolute() and not path.exists():
                path = self.run.root / named
            how = f"the model named in verify.json: `{named}`"
        else:
            ctrls = [r.controller for r in self.run.refs() if is_gss(r.controller)]
            for part in self.run.parts.values():
                ctrls += [
                    c["controller"]
                    for c in (part.summary or {}).get("cells", [])
                    if is_gss(c["controller"])
                ]
            if not ctrls:
                return "*verify.json names no model and the run has no gss episodes.*"
            p, _ = parse_learned(ctrls[0])
            path = Path(p) if p else default_model_path()
            how = f"verify.json names no model; `{ctrls[0]}` uses `{path}`"
        try:
            model = GssModel.load(path)
        except (ValueError, FileNotFoundError, OSError) as err:
            self.report.problems.append(f"model {path}: {err}")
            return f"*The model could not be read ({err}).*"
        text = table7(model)
        fig = charts.features_figure(model, self.fig_dir)
        return f"From {how}.\n\n```\n{text}\n```\n\n" + self.figure_md(fig, f"```\n{text}\n```")


SECTIONS: tuple[tuple[str, str, Callable[[_Builder], str]], ...] = (
    ("table8", "1. Simulation success rates (Table 8)", _Builder.table8),
    ("falls", "1b. Why episodes fell (phase, saturation)", _Builder.falls),
    ("table9", "2. Experiment counts (Table 9)", _Builder.table9),
    ("zmp_simulation", "3a. ZMP curves, simulation (Fig. 11)", lambda b: b.zmp("simulation")),
    ("zmp_experiment", "3b. ZMP curves, experiment (Fig. 19)", lambda b: b.zmp("experiment")),
    ("joints", "4. Joint angles against their limits (Fig. 12/16)", _Builder.joints),
    ("actions", "5. Action switching (Fig. 14/17)", _Builder.actions),
    ("success_map", "6. Success rate over ZMP and flip angle (Fig. 15)", _Builder.success_map),
    (
        "phase",
        "7. Stable and unstable points in the platform's phase space (Fig. 18)",
        _Builder.phase,
    ),
    ("features", "8. Features per value function (Table 7, Fig. 10)", _Builder.features),
)


def build_report(
    run_dir: str | Path,
    out: str | Path | None = None,
    episodes_per_motion: int = 3,
    progress: Callable[[Iterable, int, str], Iterable] | None = None,
    on_section: Callable[[str], None] | None = None,
) -> Report:
    """Write `<out>/report.md` (default out: RUN_DIR/report) with figures/ and views/."""
    if episodes_per_motion < 1:
        raise ValueError("episodes per motion must be at least 1")
    run = load_run(run_dir, progress)
    out = Path(out) if out is not None else run.root / "report"
    out.mkdir(parents=True, exist_ok=True)
    b = _Builder(run, out, episodes_per_motion)
    body = []
    for key, heading, make in SECTIONS:
        if on_section is not None:
            on_section(heading)
        try:
            text = make(b)
        except Exception as err:  # noqa: BLE001 - one broken section must not cost the rest
            log.exception("report section %s", key)
            run.problems.append(f"section '{heading}' failed: {type(err).__name__}: {err}")
            text = f"*This section failed: {type(err).__name__}: {err}*"
        b.report.sections[key] = text
        body.append(f"## {heading}\n\n{text}\n")
    head = _header(run, out)
    probs = "\n".join(f"- {p}" for p in run.problems) or "None."
    b.report.path.write_text("\n".join([head, f"## Problems\n\n{probs}\n", _contents(run), *body]))
    return b.report


def _header(run: RunDir, out: Path) -> str:
    v = run.verify
    lines = ["# Verification report", "", f"Run directory: `{run.root}`", ""]
    if v is None:
        lines.append("*No readable verify.json: the run's parameters are unknown.*")
    else:
        for part in ("simulation", "experiment"):
            if isinstance(v.get(part), dict):
                lines.append(f"- **{part}**: `{json.dumps(v[part], sort_keys=True)}`")
        lines.append(f"- **model**: {_model_name(v.get('model'))}")
    lines += [
        "",
        f"Paths below are relative to this report's directory (`cd {out}` to run the commands).",
        "",
    ]
    return "\n".join(lines)


def _model_name(model: str | None) -> str:
    """verify.json's model, or what None stands for: the model embedded in the package."""
    if model:
        return f"`{model}`"
    from gss.learning.model import default_model_path

    return f"the embedded model (`{default_model_path()}`)"


def _contents(run: RunDir) -> str:
    lines = [
        "## Contents of the run",
        "",
        "| part | traces read | with recording | summary | episodes.csv | windows.csv |",
        "|---|---|---|---|---|---|",
    ]
    for name, part in run.parts.items():
        if not part.present:
            lines.append(f"| {name} | (absent) | | | | |")
            continue
        recs = sum(r.recording is not None for r in part.refs)
        summ = "–" if part.summary is None else "yes"
        win = (
            ""
            if name != "experiment"
            else ("–" if part.windows is None else f"{len(part.windows)} rows")
        )
        eps = "–" if part.episodes is None else f"{len(part.episodes)} rows"
        lines.append(f"| {name} | {len(part.refs)} | {recs} | {summ} | {eps} | {win} |")
    return "\n".join(lines) + "\n"
