"""A grid's cells: presets, specs, the cell type, and everything about a cell's directory.

`cell_dir` is the one place that says where a cell lives (GRID/cells/<name>/); the commands, the evaluations'
result files and the state of a cell are read from there by both launchers (grid/local.py, grid/scheduler.py).
"""


from __future__ import annotations

import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from alfredmat.alfred.language_profiles import language_dir_name, load_language_profile
from alfredmat.alfred.perception import eval_dir_name, load_profile
from alfredmat.condition import Condition, parse_perturb
from alfredmat.evaluate.subgoals import RESULTS_FILE as SUBGOAL_RESULTS
from alfredmat.evaluate.subgoals import SUBDIR as SUBGOAL_DIR
from alfredmat.sim.subgoal_eval import parse_subgoals

PRESETS: dict[str, list[dict]] = {
    # Table 3: the HLSM baseline, full MAT, (i) the VILLA update, (ii) one perturbation dropped, and the
    # dropout-consistency control (MAT's objective with δ = 0: what the extra passes give without an adversary).
    "paper-table3": [
        {"perturb": "none", "alpha": 0, "optimizer": "mat"},
        {"perturb": "l,g,s", "alpha": 7, "optimizer": "mat"},
        {"perturb": "l,g,s", "alpha": 7, "optimizer": "villa"},
        {"perturb": "g,s", "alpha": 7, "optimizer": "mat"},
        {"perturb": "l,s", "alpha": 7, "optimizer": "mat"},
        {"perturb": "l,g", "alpha": 7, "optimizer": "mat"},
        {"perturb": "l,g,s", "alpha": 7, "optimizer": "rdrop"},
    ],
    # Fig. 4: α swept for full MAT.
    "paper-alpha": [{"perturb": "l,g,s", "alpha": a, "optimizer": "mat"} for a in (1, 3, 5, 7, 9, 11)],
    # The calibration of ε_m = r·‖φ_m‖_F (docs/results/epsilon/README.md): r swept for full MAT.
    "paper-epsilon": [{"perturb": "none", "alpha": 0, "optimizer": "mat"}] + [
        {"perturb": "l,g,s", "alpha": 7, "optimizer": "mat", "epsilon_ratio": r} for r in (0.01, 0.03, 0.1, 0.3, 1.0)],
}
EVAL_SPLITS = ("valid_seen", "valid_unseen")
STEPS = ("literal", "scaled")  # MAT's step: the paper's unit step (default), or η × the unit direction


@dataclass(frozen=True)
class CellSpec:
    """One grid cell: a condition (perturbation set, α, optimiser, step, ε ratio) and a seed."""

    condition: Condition
    seed: int

    @property
    def name(self) -> str:
        """Directory name: readable and unique within a grid."""
        return f"{self.condition.name}-s{self.seed}"

    def __setstate__(self, state: dict) -> None:
        """A cell pickled by an alfredmat before the Condition (a queued submitit job's) loads as it was."""
        if "condition" not in state:
            state = dict(state)
            seed = state.pop("seed")
            state = {"condition": Condition(**state), "seed": seed}
        self.__dict__.update(state)


def cell_dir(grid_out: str | Path, spec: CellSpec) -> Path:
    """The cell's run directory: GRID/cells/<cell name>/."""
    return Path(grid_out) / "cells" / spec.name


@dataclass
class GridConfig:
    """Options of `alfredmat grid`."""

    out: str
    shards: str  # a preprocess output (with train/) or the training split directory itself
    alfred_root: str
    cells: list[dict] = field(default_factory=list)  # perturb/alpha/optimizer combinations
    seeds: tuple[int, ...] = (0,)
    jobs: int = 1
    train_args: tuple[str, ...] = ()
    eval_args: tuple[str, ...] = ()
    dry_run: bool = False
    show_table: bool = True
    steps: tuple[str, ...] = ("literal",)  # crossed with every cell (`--step literal,scaled`)
    # perception profiles every cell is evaluated under (`--eval-perception oracle,low,medium,high`): no retraining
    eval_perception: tuple[str, ...] = ("oracle",)
    # ALFRED's subgoal evaluation of every cell (`--eval-subgoals all`), after the task evaluations
    eval_subgoals: str | None = None
    # language profiles every cell is evaluated under (`--eval-language original,paraphrase,...`), with the
    # oracle's perception; the original's evaluations are the perception profiles' own
    eval_language: tuple[str, ...] = ("original",)

    def __post_init__(self) -> None:
        if self.eval_subgoals is not None:
            parse_subgoals(self.eval_subgoals)  # a bad name fails here, before any cell runs
        if not self.eval_language:
            raise ValueError("eval_language: give at least one language profile")
        for p in self.eval_language:
            load_language_profile(p)  # a bad profile fails here, before any cell runs
        if not self.eval_perception:
            raise ValueError("eval_perception: give at least one perception profile")
        for p in self.eval_perception:
            load_profile(p)  # a bad profile fails here, before any cell runs
        if self.jobs < 1:
            raise ValueError(f"jobs: must be at least 1, got {self.jobs}")
        if not self.cells:
            raise ValueError("the grid has no cells: give --preset, --spec or --perturb/--alpha")
        bad = [s for s in self.steps if s not in STEPS]
        if bad or not self.steps:
            raise ValueError(f"step: expected some of {', '.join(STEPS)}, got {', '.join(self.steps) or 'none'}")

    def specs(self) -> list[CellSpec]:
        """Every cell, seeds innermost; duplicates removed (the baseline ignores α, optimiser and step)."""
        out: dict[str, CellSpec] = {}
        for c, step, seed in itertools.product(self.cells, self.steps, self.seeds):
            cond = Condition(c["perturb"], int(c["alpha"]), c["optimizer"], step, float(c.get("epsilon_ratio", 0.0)))
            spec = CellSpec(cond, seed)
            out.setdefault(spec.name, spec)
        return list(out.values())


def integers(values: tuple[str, ...] | list, what: str) -> tuple[int, ...]:
    """Whole numbers of a comma-separated option or spec list; anything else is a ValueError naming it."""
    out = []
    for v in values:
        try:
            out.append(int(v))
        except (TypeError, ValueError):
            raise ValueError(f"{what}: {v!r} is not a whole number") from None
        if isinstance(v, float) and v != int(v):
            raise ValueError(f"{what}: {v!r} is not a whole number")
    return tuple(out)


def check_cells(cfg: GridConfig) -> None:
    """Check every cell as `train` will read it (its AdversarialConfig: perturbation set, α, optimiser,
    step, ε ratio) before anything runs or is written, so that a typo is one error naming the cell, not a
    grid of failed cells. (`run_grid` itself runs what it is given: a cell that fails is recorded.)"""
    from alfredmat.adversarial import DEFAULT_EPSILON_RATIO, AdversarialConfig

    for c in cfg.cells:
        try:
            if parse_perturb(str(c["perturb"])):
                AdversarialConfig(perturb=str(c["perturb"]), alpha=int(c["alpha"]), optimizer=str(c["optimizer"]),
                                  epsilon_ratio=float(c.get("epsilon_ratio") or DEFAULT_EPSILON_RATIO))
        except (KeyError, TypeError, ValueError) as e:
            cell = ", ".join(f"{k} {v}" for k, v in c.items())
            raise ValueError(f"grid cell ({cell}): {str(e).removeprefix('AdversarialConfig: ')}") from None


def cells_from_axes(perturbs: list[str], alphas: list[int], optimizers: list[str]) -> list[dict]:
    """The full product of the given axes."""
    return [{"perturb": p, "alpha": a, "optimizer": o} for p, a, o in itertools.product(perturbs, alphas, optimizers)]


def read_spec(path: str) -> dict:
    """A grid spec TOML: [grid] perturb/alpha/adv_optimizer/step/seeds/eval_perception/eval_language lists or preset;
    [train]/[eval] args."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"{path}: cannot read grid spec ({e})") from None
    g = raw.get("grid", {})
    if "preset" in g and g["preset"] not in PRESETS:
        raise ValueError(f"{path}: unknown preset {g['preset']!r} (choose from {', '.join(PRESETS)})")
    cells = list(PRESETS[g["preset"]]) if "preset" in g else []
    if "perturb" in g:
        cells += cells_from_axes(list(g["perturb"]), list(integers(g.get("alpha", [7]), f"{path}: alpha")),
                                 list(g.get("adv_optimizer", ["mat"])))
    return {"cells": cells, "seeds": integers(g.get("seeds", [0]), f"{path}: seeds"),
            "steps": tuple(str(s) for s in g.get("step", [])),
            "eval_perception": tuple(str(s) for s in g.get("eval_perception", [])),
            "eval_subgoals": str(g["eval_subgoals"]) if "eval_subgoals" in g else None,
            "eval_language": tuple(str(s) for s in g.get("eval_language", [])),
            "train_args": tuple(str(a) for a in raw.get("train", {}).get("args", [])),
            "eval_args": tuple(str(a) for a in raw.get("eval", {}).get("args", []))}


def cell_commands(cfg: GridConfig, spec: CellSpec, resume: bool) -> list[list[str]]:
    """The cell's command lines: train (or resume), then one eval per split."""
    run = str(cell_dir(cfg.out, spec))
    c = spec.condition
    train = ["alfredmat", "train", "--shards", train_shards(cfg.shards), "--out", run, "--perturb", c.perturb,
             "--seed", str(spec.seed)]
    if not c.baseline:
        train += ["--alpha", str(c.alpha), "--adv-optimizer", c.optimizer, "--step", c.step]
        if c.epsilon_ratio:
            train += ["--epsilon-ratio", f"{c.epsilon_ratio:g}"]
    train += list(cfg.train_args) + (["--resume"] if resume else [])
    evals = [["alfredmat", "eval", "--run", run, "--split", s.removeprefix("valid_"), "--alfred-root",
              cfg.alfred_root, *([] if p == "oracle" else ["--perception", p]),
              *([] if lang == "original" else ["--language", lang]), *cfg.eval_args]
             for p, lang in eval_profiles(cfg) for s in EVAL_SPLITS]
    if cfg.eval_subgoals is not None:
        evals += [["alfredmat", "eval", "--run", run, "--split", s.removeprefix("valid_"), "--alfred-root",
                   cfg.alfred_root, "--subgoals", cfg.eval_subgoals, *cfg.eval_args] for s in EVAL_SPLITS]
    return [train, *evals]


def eval_profiles(cfg: GridConfig) -> list[tuple[str, str]]:
    """(perception, language) of each of a cell's evaluations: every perception profile with the original
    wording, then every other language profile with the oracle's perception (no cross product)."""
    out = [(p, "original") for p in cfg.eval_perception]
    return out + [("oracle", lang) for lang in cfg.eval_language if not load_language_profile(lang).is_original]


def eval_results(cfg: GridConfig, spec: CellSpec) -> list[Path]:
    """The results.json of each of the cell's evaluations, in `cell_commands` order (profile, then split):
    RUN/eval/<split> for the oracle, RUN/eval-<profile>/<split> for the others."""
    run = cell_dir(cfg.out, spec)
    out = [run / language_dir_name(eval_dir_name(load_profile(p)), load_language_profile(lang)) / s / "results.json"
           for p, lang in eval_profiles(cfg) for s in EVAL_SPLITS]
    if cfg.eval_subgoals is not None:
        out += [run / "eval" / s / SUBGOAL_DIR / SUBGOAL_RESULTS for s in EVAL_SPLITS]
    return out


def train_shards(shards: str) -> str:
    """The training split directory: SHARDS/train when SHARDS is a preprocess output, else SHARDS."""
    sub = Path(shards) / "train"
    return str(sub) if (sub / "manifest.json").is_file() else shards


def cell_state(cfg: GridConfig, spec: CellSpec) -> str:
    """done (both evaluations written), failed, partial (a run directory exists) or pending."""
    run = cell_dir(cfg.out, spec)
    if all(r.exists() for r in eval_results(cfg, spec)):
        return "done"
    rec = run / "cell.json"
    if rec.exists() and json.loads(rec.read_text()).get("status") == "failed":
        return "failed"
    return "partial" if (run / "config.toml").exists() else "pending"


def done_record(run: Path) -> dict | None:
    """The cell's cell.json when its chain finished once (status done: its training is complete), else None."""
    rec = run / "cell.json"
    data = json.loads(rec.read_text()) if rec.is_file() else {}
    return data if data.get("status") == "done" else None
