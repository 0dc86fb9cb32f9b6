"""Reading run directories: a training run's config.toml (through train's own loader), its evaluations'
results.json (eval/<split>/, and eval-<profile>/<split>/ under perception noise) and MAT's diagnostics,
into `Run`s.

Everything the report knows about a run comes through here; the statistics never open a file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from alfredmat.condition import Condition
from alfredmat.defaults import DEFAULT_EPSILON_RATIO
from alfredmat.evaluate.curve import read_run_fit
from alfredmat.evaluate.records import RunDir
from alfredmat.report.archive import read_archived_diagnostics
from alfredmat.report.subgoals import read_subgoal_results
from alfredmat.train.config import TrainConfig, config_from_dict, flatten, read_config_file
from alfredmat.util.errors import UnreadableFileError

SPLITS = ("valid_unseen", "valid_seen")
SPLIT_NAMES = {"valid_unseen": "valid unseen", "valid_seen": "valid seen"}


class ReportError(ValueError):
    """A run directory that cannot be reported."""


@dataclass
class SplitOutcome:
    """Per-episode outcomes of one run on one split, keyed by (trial, repeat_idx)."""

    success: dict[tuple[str, int], float]
    completed: dict[tuple[str, int], float]
    total: dict[tuple[str, int], float]
    task_type: dict[tuple[str, int], str]
    f1: dict[str, float] = field(default_factory=dict)
    f1_support: dict[str, int] = field(default_factory=dict)
    # `eval --subgoals` (eval/<split>/subgoals/): subgoal type → (trial, repeat_idx, subgoal_idx) → outcome
    subgoals: dict[str, dict] = field(default_factory=dict)
    teacher_forced: dict[str, float] = field(default_factory=dict)  # type_accuracy, argument_accuracy


@dataclass
class Run:
    """One run directory's condition, seed and outcomes."""

    path: str
    condition: Condition
    seed: int
    splits: dict[str, SplitOutcome]
    settings: dict[str, str] = field(default_factory=dict)
    diagnostics: dict[str, float] = field(default_factory=dict)  # MAT's, from metrics.jsonl (`read_diagnostics`)
    fit: dict[str, float] = field(default_factory=dict)  # teacher-forced on training annotations (curve's fit.json)


DIAGNOSTICS = ("delta_ratio_l", "delta_ratio_g", "delta_ratio_s", "adv_gain", "kl")


# Settings that name the row or the seed, or that say where things were, not how they were made.
_NOT_SETTINGS = {"out", "seed", "progress", "data.shards", "data.workers", "adversarial.perturb",
                 "adversarial.alpha", "adversarial.optimizer", "adversarial.literal_step", "adversarial.step",
                 "adversarial.epsilon_ratio", "adversarial.epsilon", "adversarial.impl"}
_EVAL_SETTINGS = ("policy", "every", "limit", "sample", "max_subgoals", "expert_nav")


def _as_setting(value: object) -> str:
    return ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def default_settings() -> dict[str, str]:
    """Every training setting at its default, as `_settings` spells them: what a run made before a setting
    existed ran with, so that it does not "differ" in that setting from a newer run at the default."""
    return {k: _as_setting(v) for k, v in flatten(TrainConfig(out="").to_dict()).items() if k not in _NOT_SETTINGS}


def _settings(raw: dict, run_dir: Path) -> dict[str, str]:
    """The training settings its config.toml spells out (dotted keys) and its evaluation's subset options."""
    flat = {k: _as_setting(v) for k, v in flatten(raw).items() if k not in _NOT_SETTINGS}
    ev = run_dir / "eval" / "valid_unseen"
    if (ev / "config.toml").is_file():
        eval_cfg = RunDir(ev).config()  # UnreadableFileError naming the file when damaged
        flat.update({f"eval.{k}": str(eval_cfg[k]) for k in _EVAL_SETTINGS if k in eval_cfg})
    return _only_what_acted(flat)


def _only_what_acted(flat: dict[str, str]) -> dict[str, str]:
    """Leave out settings that had no effect on the run, and say when `epochs` was only a bound, so
    the settings list is never read as `6 epochs` for a run that `max_steps` stopped long before."""
    out = dict(flat)
    if out.get("lm.name", "tiny") != "tiny":  # the tiny model's shape, unused by another language model
        out = {k: v for k, v in out.items() if not k.startswith("lm.tiny.")}
    if out.get("eval.policy", "expert") != "expert":  # navigation choice of the expert policy only
        out.pop("eval.expert_nav", None)
    if out.get("max_steps", "0") not in ("0", "") and "epochs" in out:
        out["epochs"] = f"{out['epochs']} (a bound: max_steps={out['max_steps']} stops first when it is sooner)"
    return out


def read_run(run_dir: str | Path) -> Run:
    """Read one run directory; raises ReportError naming the file and the reason. Its config.toml is
    read as train reads it (`config_from_dict`: the same defaults, checks and renamed settings)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: not a run directory")
    if (run_dir / "identity.json").is_file() or (run_dir / "episodes.jsonl").is_file():
        raise ReportError(f"{run_dir}: this is an evaluation directory, not a run (give the training run, "
                          "which holds config.toml and eval/<split>/results.json)")
    cfg_path = run_dir / "config.toml"
    try:
        raw = read_config_file(cfg_path)
        cfg = config_from_dict(raw)
    except UnreadableFileError as e:  # names the file already
        raise ReportError(str(e)) from None
    except (OSError, ValueError, TypeError) as e:  # TOMLDecodeError is a ValueError
        raise ReportError(f"{cfg_path}: cannot read ({e})") from None
    adv = cfg.adversarial  # a run from before the ratio keeps its absolute ε as `epsilon`
    ratio = 0.0 if abs(adv.epsilon_ratio - DEFAULT_EPSILON_RATIO) < 1e-12 else adv.epsilon_ratio  # 0: the default
    cond = Condition(adv.perturb, adv.alpha, adv.optimizer, adv.step, ratio, adv.epsilon, adv.implementation)
    splits = {}
    for split in SPLITS:
        res = run_dir / "eval" / split / "results.json"
        if res.exists():
            splits[split] = read_results(res)
    if not splits:
        raise ReportError(f"{run_dir}: no eval/<split>/results.json")
    diagnostics = read_diagnostics(run_dir / "metrics.jsonl")
    archived = None if diagnostics else _archived(run_dir)  # an archived run keeps the figures, not the steps
    if archived:
        diagnostics = {k: float(v) for k, v in archived.items() if k in DIAGNOSTICS or k == "steps"}
    try:
        fit = read_run_fit(run_dir) or {}
    except UnreadableFileError as e:
        raise ReportError(str(e)) from None
    fit = {k: float(fit[k]) for k in ("type_accuracy", "argument_accuracy", "episodes") if k in fit}
    return Run(str(run_dir), cond, cfg.seed, splits, _settings(raw, run_dir), diagnostics, fit)


def read_diagnostics(path: Path, tail: float = 0.1) -> dict[str, float]:
    """MAT's diagnostics (DIAGNOSTICS) averaged over the last `tail` fraction of a run's steps; {} without them."""
    if not path.is_file():
        return {}
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut by a crash
    rows = [r for r in rows if all(k in r for k in DIAGNOSTICS)]
    if not rows:
        return {}
    last = rows[-max(1, int(round(len(rows) * tail))):]
    return {k: float(np.mean([r[k] for r in last])) for k in DIAGNOSTICS} | {"steps": float(len(rows))}


def _archived(run_dir: Path) -> dict | None:
    try:
        return read_archived_diagnostics(run_dir)
    except UnreadableFileError as e:
        raise ReportError(str(e)) from None


def read_results_file(path: Path) -> dict:
    """An evaluation's results.json (`path`) through its one reader (`RunDir.results`); ReportError naming the
    file when it cannot be read, so that the report leaves that run out with the reason."""
    try:
        return RunDir(path.parent).results(path.name)
    except UnreadableFileError as e:  # names the file already
        raise ReportError(str(e)) from None
    except OSError as e:
        raise ReportError(f"{path}: cannot read ({e})") from None


def read_results(path: Path) -> SplitOutcome:
    """One evaluation's per-episode outcomes (results.json at `path`), with its F1 support (f1.json) and its
    closed-loop subgoal outcomes (`eval --subgoals`), if any."""
    data = read_results_file(path)
    out = SplitOutcome({}, {}, {}, {})
    for name, ok in (("successes", 1.0), ("failures", 0.0)):
        for ep in data.get(name, []):
            key = (str(ep["trial"]), int(ep["repeat_idx"]))
            out.success[key] = ok
            out.completed[key] = float(ep["completed_goal_conditions"])
            out.total[key] = float(ep["total_goal_conditions"])
            out.task_type[key] = str(ep.get("type", ""))
    out.f1 = {k: float(v) for k, v in (data.get("per_subgoal_f1") or {}).items()}
    out.teacher_forced = {k: float(v) for k, v in (data.get("teacher_forced") or {}).items()
                          if k in ("type_accuracy", "argument_accuracy")}
    try:
        f1 = RunDir(path.parent).f1()
        out.subgoals = read_subgoal_results(path.parent)
    except ValueError as e:  # an UnreadableFileError naming the file
        raise ReportError(str(e)) from None
    if f1 is not None:
        out.f1_support = {k: int(v.get("support", 0)) for k, v in f1.get("per_type", {}).items()}
    return out


def profile_dirs(run_dir: str | Path) -> dict[str, Path]:
    """Profile name → the run's evaluation directory under it (eval/ is the oracle's)."""
    run_dir = Path(run_dir)
    out = {"oracle": run_dir / "eval"} if (run_dir / "eval").is_dir() else {}
    for d in sorted(run_dir.glob("eval-*")):
        if d.is_dir() and "-lang-" not in d.name:  # eval-lang-<profile>: report/language.py
            out[d.name.removeprefix("eval-")] = d
    return out
