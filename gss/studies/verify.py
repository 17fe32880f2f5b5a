"""`gss verify`: the paper's verification protocol in one run directory.

Two parts, both on seeds disjoint from the model's training seeds and the same for every
controller (paired comparisons):

- `simulation/` — Section 5.1 / Table 8: for each motion, without and with impact, N episodes of
  the learned stabilizer and of every model-based controller that applies, on the simulation
  preset; the oracle (seeds some controller survived) comes with it.
- `experiment/` — Section 6.2: each motion on its Table 9 row (double row 4, single row 2,
  stepping row 1), K episodes per controller, each cut into 3 s stability windows: a window is
  unstable when Eq. 19 fails inside it. Table 9 counts and the Fig. 18 phase-space points come
  from the windows.

Every episode keeps a compact trace (gss.studies.traces) and the first seeds of the learned
stabilizer's cells a full recording, so `gss report` can draw the paper's figures from the run.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gss.catalog import CONTROLLER_NAMES, MOTIONS, applies
from gss.studies.evaluate import all_cells, evaluate
from platform_sim.presets import get_preset

VERIFY_VERSION = 1
BASELINES = ("fixed", "track1", "track2", "track3")  # the stiff posture, plain tracking
SECTION_6_2_PRESETS = {"double": "table9-row4", "single": "table9-row2", "stepping": "table9-row1"}


@dataclass
class VerifyConfig:
    model: str | None = None  # a model file; None: the embedded default
    motions: list[str] = field(default_factory=lambda: list(MOTIONS))
    controllers: list[str] = field(default_factory=lambda: list(CONTROLLER_NAMES))
    baselines: list[str] = field(default_factory=lambda: ["fixed"])  # floors, not in the oracle
    preset: str = "sim-tilt"
    episodes: int = 20
    seed: int = 1000
    duration: float = 20.0
    impact_kind: str = "platform"
    experiment_episodes: int = 20
    experiment_seed: int = 1000
    experiment_duration: float = 12.0
    window: float = 3.0
    record: int = 1  # full recordings of the first seeds of each learned-stabilizer cell

    @property
    def gss(self) -> str:
        return "gss" if self.model is None else f"gss:{self.model}"

    @property
    def all_controllers(self) -> list[str]:
        """Every controller each cell runs: the learned stabilizer, Table 5's, the baselines."""
        return [self.gss, *self.controllers, *self.baselines]

    def validate(self) -> None:
        get_preset(self.preset)
        for m in self.motions:
            if m not in MOTIONS:
                raise ValueError(f"unknown motion {m!r}; use {', '.join(MOTIONS)}")
        for c in self.controllers:
            if c not in CONTROLLER_NAMES:
                raise ValueError(f"unknown controller {c!r}; use TC1 … FB3")
        for c in self.baselines:
            if c not in BASELINES:
                raise ValueError(f"unknown baseline {c!r}; use {', '.join(BASELINES)}")
        if self.episodes < 1 or self.experiment_episodes < 0 or self.record < 0:
            raise ValueError("episode counts must be positive (experiment episodes may be 0)")
        if not (self.duration > 0 and self.experiment_duration > 0 and self.window > 0):
            raise ValueError("durations and the window must be positive")
        if self.window > self.experiment_duration:
            raise ValueError("the stability window is longer than an experiment episode")


def training_seeds(model: str | None) -> list[int] | None:
    """The seeds the model was trained on, when its file records them."""
    from gss.learning.model import GssModel, default_model_path

    meta = GssModel.load(model or default_model_path()).meta
    seeds = meta.get("training_seeds")
    return None if seeds is None else [int(s) for s in seeds]


def check_disjoint(cfg: VerifyConfig, seeds: list[int] | None) -> str:
    """Refuse verification seeds the model was trained on; say when that cannot be checked."""
    if seeds is None:
        return "the model does not record its training seeds: disjointness not checked"
    used = set(range(cfg.seed, cfg.seed + cfg.episodes))
    if cfg.experiment_episodes:
        used |= set(range(cfg.experiment_seed, cfg.experiment_seed + cfg.experiment_episodes))
    overlap = sorted(used & set(seeds))
    if overlap:
        raise ValueError(
            f"verification seeds {overlap[0]}…{overlap[-1]} ({len(overlap)} seeds) were used to "
            "train the model; choose --seed/--experiment-seed outside its training seeds "
            f"({min(seeds)}–{max(seeds)})"
        )
    return f"seeds disjoint from the model's {len(set(seeds))} training seeds"


def run_verify(
    cfg: VerifyConfig, out: Path, workers: int | None = None, address: str | None = None
) -> dict:
    """Both parts into `out`; returns what verify.json holds. Resumable like `gss evaluate`."""
    cfg.validate()
    disjoint = check_disjoint(cfg, training_seeds(cfg.model))
    out.mkdir(parents=True, exist_ok=True)
    controllers = cfg.all_controllers
    info: dict = {
        "version": VERIFY_VERSION,
        "model": cfg.model,
        "seeds": disjoint,
        "config": asdict(cfg),
        "simulation": {
            "preset": cfg.preset,
            "motions": cfg.motions,
            "controllers": controllers,
            "episodes": cfg.episodes,
            "seed": cfg.seed,
            "duration": cfg.duration,
            "impact_kind": cfg.impact_kind,
        },
    }
    if cfg.experiment_episodes:
        info["experiment"] = {
            "presets": {m: SECTION_6_2_PRESETS[m] for m in cfg.motions},
            "motions": cfg.motions,
            "controllers": controllers,
            "episodes": cfg.experiment_episodes,
            "seed": cfg.experiment_seed,
            "duration": cfg.experiment_duration,
            "window": cfg.window,
        }
    (out / "verify.json").write_text(json.dumps(info, indent=2))
    sim_cells = all_cells(controllers, cfg.motions, [cfg.preset], [None, cfg.impact_kind])
    evaluate(
        sim_cells,
        cfg.episodes,
        cfg.seed,
        cfg.duration,
        out / "simulation",
        workers,
        address=address,
        traces=True,
        record_first=cfg.record,
        label="verify: simulation",
    )
    if cfg.experiment_episodes:
        exp_cells = [
            c
            for m in cfg.motions
            for c in all_cells(controllers, [m], [SECTION_6_2_PRESETS[m]], [None])
        ]
        evaluate(
            exp_cells,
            cfg.experiment_episodes,
            cfg.experiment_seed,
            cfg.experiment_duration,
            out / "experiment",
            workers,
            address=address,
            traces=True,
            record_first=cfg.record,
            window=cfg.window,
            label="verify: experiment",
        )
    info["recorded"] = sorted(str(p.relative_to(out)) for p in out.glob("*/recordings/**/*.rrd"))
    (out / "verify.json").write_text(json.dumps(info, indent=2))
    return info


def episode_count(cfg: VerifyConfig) -> int:
    """Episodes the run will hold (cells a controller does not apply to are not run)."""
    controllers = cfg.all_controllers
    per_motion = {m: sum(applies(c, m) for c in controllers) for m in cfg.motions}
    sim = 2 * cfg.episodes * sum(per_motion.values())
    return sim + cfg.experiment_episodes * sum(per_motion.values())


def experiment_counts(run_dir: Path) -> list[dict]:
    """Table 9-style success/overall per motion and controller: episodes and 3 s windows."""
    exp = run_dir / "experiment"
    if not (exp / "episodes.csv").exists():
        return []
    counts: dict[tuple[str, str, str], dict] = {}
    with (exp / "episodes.csv").open() as fh:
        for r in csv.DictReader(fh):
            c = counts.setdefault(
                (r["motion"], r["preset"], r["controller"]),
                {"episodes": 0, "successes": 0, "windows": 0, "stable": 0},
            )
            c["episodes"] += 1
            c["successes"] += r["success"] == "True"
    if (exp / "windows.csv").exists():
        with (exp / "windows.csv").open() as fh:
            for r in csv.DictReader(fh):
                c = counts.get((r["motion"], r["preset"], r["controller"]))
                if c is not None:
                    c["windows"] += 1
                    c["stable"] += r["stable"] == "True"
    return [
        {"motion": m, "preset": p, "controller": ctrl, **c}
        for (m, p, ctrl), c in sorted(counts.items(), key=lambda kv: _order(kv[0]))
    ]


def _order(key: tuple[str, str, str]) -> tuple:
    motion, _, ctrl = key
    rank = CONTROLLER_NAMES.index(ctrl) if ctrl in CONTROLLER_NAMES else -1
    return (MOTIONS.index(motion) if motion in MOTIONS else 99, rank, ctrl)


def experiment_table(rows: list[dict]) -> str:
    """The Section 6.2 counts as text: success/overall in episodes and in stability windows."""
    lines = [f"{'motion':10s}{'preset':14s}{'controller':12s}{'episodes':>12s}{'windows':>14s}"]
    for r in rows:
        ep = f"{r['successes']}/{r['episodes']}"
        win = f"{r['stable']}/{r['windows']}"
        lines.append(f"{r['motion']:10s}{r['preset']:14s}{r['controller']:12s}{ep:>12s}{win:>14s}")
    return "\n".join(lines)
