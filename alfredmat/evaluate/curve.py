"""Learning curves: every checkpoint of a training run evaluated as the final one would be.

`alfredmat curve --run RUN` evaluates each checkpoint in RUN/checkpoints/ on whole valid_seen and
valid_unseen (closed-loop SR and GC, and the teacher-forced accuracies the evaluation computes beside them)
and teacher-forced on a fixed subset of the training split (the first `fit_episodes` annotations of the
shards: how well the model fits what it was trained on). Each checkpoint's evaluations go to
RUN/curve/step_NNNNNNNN/<split>/ and resume like any `alfredmat eval`; curve.csv and curve.png are
rewritten from them at the end, so a killed curve continues where it stopped and a checkpoint added by a
resumed training run is picked up by the next call. `--checkpoints last` scores the final checkpoint only;
on a finished grid cell it takes the folds from the cell's own eval/<split>/ (the grid evaluated that
checkpoint already), so what it adds is the fit that the report's generalisation gaps read.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from alfredmat.evaluate.config import Device, EvalConfig
from alfredmat.evaluate.records import RESULTS_FILE, RunDir
from alfredmat.util.errors import read_json
from alfredmat.util.io import atomic_write_text
from alfredmat.util.options import CONFIG_ONLY, flag

CURVE_DIR = "curve"
SPLITS = ("valid_seen", "valid_unseen")
FIT_FILE = "fit.json"
COLUMNS = ("step", "epoch", *(f"{s}_{m}" for s in SPLITS for m in ("sr", "gc", "type_acc", "arg_acc")),
           "fit_type_acc", "fit_arg_acc", "fit_episodes")


@dataclass(frozen=True)
class CurveConfig:
    """What `alfredmat curve` evaluates.

    Attributes:
        run: training run directory; every checkpoint in RUN/checkpoints/ is evaluated.
        alfred_root: ALFRED checkout the evaluations score against.
        fit_episodes: training annotations scored teacher-forced (the fit: the first N of its shards).
        every: every K-th episode of each validation fold (1 = whole folds).
        workers: evaluation worker processes.
        device: where the model runs.
        train_shards: the training split's shards (default: the run's own, from its config.toml).
        checkpoints: all: every checkpoint | last: the final one only (a finished grid cell: its folds are
            taken from the cell's own eval/<split>/ when those evaluated it, so only the fit is new).
    """

    run: str
    alfred_root: str
    fit_episodes: int = field(default=2000, metadata=flag(min=0))
    every: int = field(default=1, metadata=flag(min=1))
    workers: int = field(default=1, metadata=flag(min=1))
    device: Device = "cpu"
    train_shards: str | None = field(default=None, metadata=CONFIG_ONLY)
    checkpoints: Literal["all", "last"] = "all"

    def __post_init__(self) -> None:
        if self.fit_episodes < 0 or self.every < 1 or self.workers < 1:
            raise ValueError(f"CurveConfig: fit_episodes must be >= 0, every and workers >= 1, got {self}")


def checkpoint_steps(run: Path) -> list[tuple[int, Path]]:
    """(step, step directory) of every regular checkpoint of the run, in step order (not the interim one of a
    run stopped between its checkpoints: the uninterrupted run has none there)."""
    from alfredmat.train.checkpoint import interim_checkpoints

    found, interim = [], interim_checkpoints(run / "checkpoints")
    for d in sorted((run / "checkpoints").glob("step_*")):
        if (d / "checkpoint.pt").is_file() and d.name[5:].isdigit() and d.name not in interim:
            found.append((int(d.name[5:]), d))
    return found


def training_config(run: Path):
    """The run's TrainConfig, read as `alfredmat train` reads it (its one reader: defaults, checks, old names)."""
    from alfredmat.train.config import config_from_dict, read_config_file

    return config_from_dict(read_config_file(run / "config.toml"))


def steps_per_epoch(run: Path, train_shards: Path) -> int:
    """Optimiser steps in one epoch of the run (one rank): ⌈annotations / batch size⌉."""
    from alfredmat.preprocess.manifest import Manifest

    data = training_config(run).data
    episodes = Manifest.read(train_shards).counts["annotations"]
    if data.limit_episodes:
        episodes = min(episodes, data.limit_episodes)
    return math.ceil(episodes / data.batch_size)


def _split_row(data: dict[str, Any], split: str) -> dict[str, float]:
    """One split's columns of a curve row, from its evaluation's results.json."""
    overall, tf = data["results"]["all"], data.get("teacher_forced") or {}
    return {f"{split}_sr": overall["success"]["success_rate"],
            f"{split}_gc": overall["goal_condition_success"]["goal_condition_success_rate"],
            f"{split}_type_acc": tf.get("type_accuracy", float("nan")),
            f"{split}_arg_acc": tf.get("argument_accuracy", float("nan"))}


def _runs_own_evaluation(run_dir: Path, split: str, cfg: CurveConfig, checkpoint: Path, last: Path) -> RunDir | None:
    """RUN/eval/<split> when it is this checkpoint's evaluation as the curve would make it: of the run's last
    checkpoint (named, or read as the last by an evaluation that finished after it was written), with the
    same --every, the oracle perception and the original language; None otherwise."""
    own = RunDir(run_dir / "eval" / split)
    if checkpoint != last or not (own.path / RESULTS_FILE).is_file():
        return None
    done = own.results().get("config", {})
    named = done.get("checkpoint")  # a step directory or its checkpoint.pt; None: the run's last when it ran,
    written_after = (own.path / RESULTS_FILE).stat().st_mtime >= (checkpoint / "checkpoint.pt").stat().st_mtime
    same = checkpoint.name in Path(named).parts if named else written_after  # which is this one if it came after
    as_curve = (done.get("every") == cfg.every and done.get("policy") == "model" and not done.get("limit")
                and not done.get("max_subgoals")
                and done.get("perception", "oracle") == "oracle" and done.get("language", "original") == "original")
    return own if same and as_curve else None


def _check_same_evaluation(evaluation: RunDir, cfg: CurveConfig, checkpoint: Path) -> None:
    """An existing evaluation is reused only when it evaluated this checkpoint with this episode subset."""
    results_file = evaluation.path / RESULTS_FILE
    done = evaluation.results().get("config", {})
    if done.get("every") != cfg.every or Path(done.get("checkpoint") or "").name != checkpoint.name:
        raise ValueError(f"{results_file}: evaluated with --every {done.get('every')} on {done.get('checkpoint')}, "
                         f"not --every {cfg.every} on {checkpoint}; remove {results_file.parent.parent} to evaluate again")


def read_fit(out: Path) -> dict[str, Any] | None:
    """A checkpoint's cached fit (fit.json, written by `_fit`), None before the first; the one reader of that
    file, an UnreadableFileError naming it when damaged."""
    path = out / FIT_FILE
    return read_json(path, "delete it to score the fit again") if path.is_file() else None


def read_run_fit(run_dir: Path) -> dict[str, Any] | None:
    """The fit of the checkpoint a run's evaluations read (its last): RUN/curve/<last>/fit.json, or RUN/fit.json
    in a slim copy (`report --archive`); None when it was not scored (`alfredmat curve --checkpoints last`)."""
    archived = read_fit(run_dir)
    if archived is not None:
        return archived
    pointer = run_dir / "checkpoints" / "last"
    return read_fit(run_dir / CURVE_DIR / pointer.read_text().strip()) if pointer.is_file() else None


def _fit(cfg: CurveConfig, checkpoint: Path, shards: Path, out: Path) -> dict[str, Any]:
    """Teacher-forced figures on the first fit_episodes training annotations (cached in fit.json, and scored
    again when it holds another number of annotations)."""
    cached = read_fit(out)
    if cached is not None and cached.get("requested") == cfg.fit_episodes and cached.get("shards") == str(shards):
        return cached
    from alfredmat.evaluate.teacher_forced import teacher_forced
    from alfredmat.train.checkpoint import load_predictor

    tf = teacher_forced(load_predictor(str(checkpoint), cfg.device), str(shards),
                        limit_episodes=cfg.fit_episodes, show_progress=False)
    fit = {"shards": str(shards), "requested": cfg.fit_episodes, "type_accuracy": tf.type_accuracy,
           "argument_accuracy": tf.argument_accuracy, "episodes": tf.episodes}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / FIT_FILE, json.dumps(fit, indent=1) + "\n")
    return fit


def run(cfg: CurveConfig, progress: Callable[[str], Any] | None = None) -> list[dict[str, float]]:
    """Evaluate every checkpoint not yet evaluated; returns the curve's rows and writes curve.csv/png."""
    from alfredmat.evaluate import job

    run_dir = Path(cfg.run)
    checkpoints = checkpoint_steps(run_dir)
    if not checkpoints:
        raise FileNotFoundError(f"{run_dir}: no checkpoints in {run_dir / 'checkpoints'}")
    shards = Path(cfg.train_shards or training_config(run_dir).data.shards)
    per_epoch = steps_per_epoch(run_dir, shards)
    last = checkpoints[-1][1]
    if cfg.checkpoints == "last":
        checkpoints = checkpoints[-1:]
    rows = []
    for step, ckpt in checkpoints:
        out = run_dir / CURVE_DIR / ckpt.name
        row: dict[str, float] = {"step": step, "epoch": round(step / per_epoch, 3)}
        for split in SPLITS:
            if progress:
                progress(f"step {step}: {split}")
            evaluation = RunDir(out / split)
            if (evaluation.path / RESULTS_FILE).is_file():
                _check_same_evaluation(evaluation, cfg, ckpt)
            elif (own := _runs_own_evaluation(run_dir, split, cfg, ckpt, last)) is not None:
                evaluation = own
            else:
                job.run(EvalConfig(cfg.alfred_root, split, str(out / split), "model", run=str(run_dir),
                                   checkpoint=str(ckpt), every=cfg.every, device=cfg.device), workers=cfg.workers)
            row.update(_split_row(evaluation.results(), split))
        if cfg.fit_episodes:
            if progress:
                progress(f"step {step}: fit on {cfg.fit_episodes} train annotations")
            fit = _fit(cfg, ckpt, shards, out)
            row.update({"fit_type_acc": fit["type_accuracy"], "fit_arg_acc": fit["argument_accuracy"],
                        "fit_episodes": fit["episodes"]})
        rows.append(row)
    write_curve(rows, run_dir / CURVE_DIR)
    return rows


def write_curve(rows: list[dict[str, float]], out: Path) -> None:
    """curve.csv (COLUMNS, one row per checkpoint) and curve.png (SR and teacher-forced type accuracy)."""
    out.mkdir(parents=True, exist_ok=True)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(COLUMNS), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "curve.csv", text.getvalue())
    plot_curves({"": rows}, out / "curve.png")


def plot_curves(curves: dict[str, list[dict[str, float]]], path: Path) -> None:
    """SR (both folds) and teacher-forced subgoal-type accuracy (fit, both folds) against epochs, one line
    style per fold and one colour per named curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_sr, ax_tf) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120)
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for colour, (name, rows) in zip(palette, curves.items()):
        epochs = [r["epoch"] for r in rows]
        label = f"{name} " if name else ""
        for split, style in (("valid_seen", "--"), ("valid_unseen", "-")):
            ax_sr.plot(epochs, [100 * r[f"{split}_sr"] for r in rows], style, color=colour, marker="o", ms=3,
                       label=f"{label}{split}")
            ax_tf.plot(epochs, [r[f"{split}_type_acc"] for r in rows], style, color=colour, marker="o", ms=3,
                       label=f"{label}{split}")
        if all("fit_type_acc" in r for r in rows):
            ax_tf.plot(epochs, [r["fit_type_acc"] for r in rows], ":", color=colour, marker="^", ms=3,
                       label=f"{label}train (fit)")
    ax_sr.set(xlabel="epoch", ylabel="SR (%)", title="closed-loop success")
    ax_tf.set(xlabel="epoch", ylabel="subgoal-type accuracy", title="teacher-forced")
    for ax in (ax_sr, ax_tf):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, handlelength=4)  # long enough a handle to show the folds' dash patterns
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)
