"""A grid's cells: presets, specs, the grid `alfredmat grid`'s options describe (`grid_config`), and
everything about a cell's directory (the cell type and the settings are in grid/config.py).

`cell_dir` is the one place that says where a cell lives (GRID/cells/<name>/); the commands, the evaluations'
result files and the state of a cell are read from there by both launchers (grid/local.py, grid/scheduler.py).
"""

from __future__ import annotations

import itertools
import json
import os
import shlex
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

from alfredmat.alfred.language_profiles import load_language_profile
from alfredmat.condition import default_impl, parse_perturb
from alfredmat.evaluate.config import default_out
from alfredmat.evaluate.parallel import default_workers
from alfredmat.evaluate.subgoals import RESULTS_FILE as SUBGOAL_RESULTS
from alfredmat.grid.config import CellSpec, GridCommand, GridConfig
from alfredmat.util.errors import read_json
from alfredmat.util.io import atomic_write_text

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
CELL_FILE = "cell.json"  # a cell's record (`write_cell_record`), in its directory


def cell_dir(grid_out: str | Path, spec: CellSpec) -> Path:
    """The cell's run directory: GRID/cells/<cell name>/."""
    return Path(grid_out) / "cells" / spec.name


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
    from alfredmat.adversarial_config import DEFAULT_EPSILON_RATIO, AdversarialConfig

    for c in cfg.cells:
        try:
            if parse_perturb(str(c["perturb"])):
                AdversarialConfig(perturb=str(c["perturb"]), alpha=int(c["alpha"]), optimizer=str(c["optimizer"]),
                                  epsilon_ratio=float(c.get("epsilon_ratio") or DEFAULT_EPSILON_RATIO))
        except (KeyError, TypeError, ValueError) as e:
            cell = ", ".join(f"{k} {v}" for k, v in c.items())
            raise ValueError(f"grid cell ({cell}): {str(e).removeprefix('AdversarialConfig: ')}") from None


def cells_from_axes(perturbs: Sequence[str], alphas: Sequence[int], optimizers: Sequence[str],
                    impls: Sequence[str] = ("auto",)) -> list[dict]:
    """The product of the given axes; an implementation other than auto is named in its cell (rdrop × fused,
    which train refuses, is left out: rdrop's fused passes would be identical)."""
    return [{"perturb": p, "alpha": a, "optimizer": o, **({"impl": i} if i != "auto" else {})}
            for p, a, o, i in itertools.product(perturbs, alphas, optimizers, impls)
            if not (o == "rdrop" and i == "fused")]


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
                                 list(g.get("adv_optimizer", ["mat"])), list(g.get("adv_impl", ["auto"])))
    return {"cells": cells, "seeds": integers(g.get("seeds", [0]), f"{path}: seeds"),
            "steps": tuple(str(s) for s in g.get("step", [])),
            "eval_perception": tuple(str(s) for s in g.get("eval_perception", [])),
            "eval_subgoals": str(g["eval_subgoals"]) if "eval_subgoals" in g else None,
            "eval_language": tuple(str(s) for s in g.get("eval_language", [])),
            "train_args": tuple(str(a) for a in raw.get("train", {}).get("args", [])),
            "eval_args": tuple(str(a) for a in raw.get("eval", {}).get("args", []))}


def grid_config(cmd: GridCommand) -> GridConfig:
    """The grid `alfredmat grid`'s options describe: the spec's cells, then the preset's, then the axes'
    (--perturb × --alpha × --adv-optimizer × --adv-impl); a spec's seeds, steps and profiles replace the options', its
    train and eval args come before theirs. A ValueError for anything unusable, before anything runs."""
    if any(not p.strip() for p in cmd.perturb):
        raise ValueError("--perturb '': empty; give any of l, g, s (e.g. l,g,s), or none for no perturbation")
    extra = read_spec(cmd.spec) if cmd.spec else {}
    cells = list(extra.get("cells", []))
    if cmd.preset:
        if cmd.preset not in PRESETS:
            raise ValueError(f"unknown preset {cmd.preset!r} (choose from {', '.join(PRESETS)})")
        cells += PRESETS[cmd.preset]
    if cmd.perturb:
        cells += cells_from_axes(list(cmd.perturb), list(integers(cmd.alpha, "--alpha")), list(cmd.adv_optimizer),
                                 list(cmd.adv_impl))
    return GridConfig(cmd.out, cmd.shards, cmd.alfred_root, cells, extra.get("seeds") or integers(cmd.seeds, "--seeds"),
                      cmd.jobs, tuple(extra.get("train_args", ())) + tuple(shlex.split(cmd.train_args)),
                      tuple(extra.get("eval_args", ())) + tuple(shlex.split(cmd.eval_args)), cmd.dry_run,
                      steps=extra.get("steps") or cmd.step,
                      eval_perception=extra.get("eval_perception") or cmd.eval_perception,
                      eval_subgoals=extra.get("eval_subgoals") or cmd.eval_subgoals,
                      eval_language=extra.get("eval_language") or cmd.eval_language)


def cell_commands(cfg: GridConfig, spec: CellSpec, resume: bool) -> list[list[str]]:
    """The cell's command lines: train (or resume), then one eval per split."""
    run = str(cell_dir(cfg.out, spec))
    c = spec.condition
    train = ["alfredmat", "train", "--shards", train_shards(cfg.shards), "--out", run, "--perturb", c.perturb,
             "--seed", str(spec.seed)]
    if not c.baseline:
        train += ["--alpha", str(c.alpha), "--adv-optimizer", c.optimizer, "--step", c.step]
        if c.impl != default_impl(c.optimizer):
            train += ["--adv-impl", c.impl]
        if c.epsilon_ratio:
            train += ["--epsilon-ratio", f"{c.epsilon_ratio:g}"]
    train += list(cfg.train_args) + (["--resume"] if resume else [])
    workers = [] if "--workers" in cfg.eval_args else ["--workers", str(eval_workers(cfg.jobs))]
    evals = [["alfredmat", "eval", "--run", run, "--split", s.removeprefix("valid_"), "--alfred-root",
              cfg.alfred_root, *([] if p == "oracle" else ["--perception", p]),
              *([] if lang == "original" else ["--language", lang]), *workers, *cfg.eval_args]
             for p, lang in eval_profiles(cfg) for s in EVAL_SPLITS]
    if cfg.eval_subgoals is not None:
        evals += [["alfredmat", "eval", "--run", run, "--split", s.removeprefix("valid_"), "--alfred-root",
                   cfg.alfred_root, "--subgoals", cfg.eval_subgoals, *cfg.eval_args] for s in EVAL_SPLITS]
    return [train, *evals]


def eval_workers(jobs: int, environ: Mapping[str, str] | None = None, cores: int | None = None) -> int:
    """Worker processes of a cell's task-mode evaluation: one per thread the cell's commands get (the user's
    OMP_NUM_THREADS, else the cores shared out between `jobs` cells), one thread each, because one process
    splitting an episode's batch-of-one forward over two threads waits on the other core (docs/evaluation.md,
    "Speed"); the records are the one-process run's line for line."""
    env = os.environ if environ is None else environ
    if env.get("OMP_NUM_THREADS", "").isdigit():
        return max(1, int(env["OMP_NUM_THREADS"]))
    return max(1, (cores or default_workers()) // jobs)


def eval_profiles(cfg: GridConfig) -> list[tuple[str, str]]:
    """(perception, language) of each of a cell's evaluations: every perception profile with the original
    wording, then every other language profile with the oracle's perception (no cross product)."""
    out = [(p, "original") for p in cfg.eval_perception]
    return out + [("oracle", lang) for lang in cfg.eval_language if not load_language_profile(lang).is_original]


def eval_results(cfg: GridConfig, spec: CellSpec) -> list[Path]:
    """The results.json of each of the cell's evaluations, in `cell_commands` order (profile, then split):
    RUN/eval/<split> for the oracle, RUN/eval-<profile>/<split> for the others."""
    run = cell_dir(cfg.out, spec)
    out = [Path(default_out(run, s, "model", p, lang)) / "results.json" for p, lang in eval_profiles(cfg)
           for s in EVAL_SPLITS]
    if cfg.eval_subgoals is not None:
        out += [Path(default_out(run, s, subgoals=True)) / SUBGOAL_RESULTS for s in EVAL_SPLITS]
    return out


def train_shards(shards: str) -> str:
    """The training split directory: SHARDS/train when SHARDS is a preprocess output, else SHARDS."""
    sub = Path(shards) / "train"
    return str(sub) if (sub / "manifest.json").is_file() else shards


def cell_state(cfg: GridConfig, spec: CellSpec) -> str:
    """done (both evaluations written), failed, stopped (by a signal), partial (a run directory exists) or
    pending."""
    run = cell_dir(cfg.out, spec)
    if all(r.exists() for r in eval_results(cfg, spec)):
        return "done"
    if (status := read_cell_record(run).get("status")) in ("failed", "stopped"):
        return status
    return "partial" if (run / "config.toml").exists() else "pending"


def write_cell_record(run: Path, status: str, error: str, seconds: float, spec: CellSpec) -> None:
    """RUN/cell.json when the cell's chain ends (status done or failed, the error, its seconds in all, its
    condition and seed), atomically; `read_cell_record` reads it back."""
    atomic_write_text(run / CELL_FILE, json.dumps({"status": status, "error": error, "seconds": round(seconds, 1),
                                                   "cell": {**asdict(spec.condition), "seed": spec.seed}},
                                                  indent=1) + "\n")


GRID_FILE, STATUS_FILE = "grid.json", "status.json"


def read_grid_record(out: Path) -> dict:
    """OUT/grid.json (every invocation, the cells, the submitit jobs), {} before the first; the one reader of
    that file. A damaged one is an UnreadableFileError naming it."""
    path = out / GRID_FILE
    return read_json(path, "move it aside and run the grid again: the cells' states are read from their files") \
        if path.is_file() else {}


def read_grid_status(out: Path) -> dict:
    """OUT/status.json (cell → state when a grid last ended), {} before the first; the one reader of that file."""
    path = out / STATUS_FILE
    return read_json(path, "delete it: it is rewritten when the grid ends") if path.is_file() else {}


def update_grid_status(out: Path, states: dict[str, str]) -> None:
    """Merge `states` (cell → state) into OUT/status.json, atomically: the cells of other invocations keep theirs."""
    atomic_write_text(out / STATUS_FILE, json.dumps({**read_grid_status(out), **states}, indent=1) + "\n")


def read_cell_record(run: Path) -> dict:
    """RUN/cell.json, {} before the chain first ended; the one reader of that file (the launchers' `cell_state`
    and `run_cell`). A damaged one is an UnreadableFileError naming it."""
    path = run / CELL_FILE
    return read_json(path, "delete it and run the grid again: the cell's state is then read from its files") \
        if path.is_file() else {}
