"""`alfredmat report --archive DIR`: slim copies of run directories that `alfredmat report` reads like
the originals, small enough to commit next to a results page.

A grid cell's directory holds checkpoints (MB each), a per-step metrics.jsonl (~1.5 MB at 2,000
steps) and per-episode records; the report needs only each episode's outcome, the F1 tables, the
configs, MAT's diagnostics over the last tenth of training and, for evaluations under perception
noise (eval-<profile>/), the same per profile with its measured noise totals. The archive keeps exactly those
(episode entries cut to the fields the report reads, the diagnostics as computed from the full
metrics.jsonl), about 0.1 MB per split, so a results page can be rebuilt from the repository, and the
training curve as means over bins of CURVE_BIN steps (curve.json, a few kB), so that later runs can be
compared with this one's curve, not only with its end point.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from alfredmat.evaluate.curve import FIT_FILE, read_run_fit
from alfredmat.evaluate.records import RunDir
from alfredmat.util.errors import read_json
from alfredmat.util.io import atomic_write_text
from alfredmat.util.jsonl import read_jsonl

SPLITS = ("valid_seen", "valid_unseen")
EPISODE_FIELDS = ("trial", "repeat_idx", "type", "completed_goal_conditions", "total_goal_conditions")
RESULT_KEYS = ("results", "per_subgoal_f1", "errors", "config", "teacher_forced", "perception", "language")
COPIED = ("config.toml", "cell.json", "run.json", "derived.json", "starts.jsonl")
EVAL_COPIED = ("f1.json", "config.toml", "run.json")
DIAGNOSTICS_FILE = "diagnostics.json"
CURVE_FILE = "curve.json"
CURVE_BIN = 50  # steps per point of the archived curve
CURVE_FIELDS = ("loss", "clean", "type", "arg", "mask", "type_acc", "arg_acc", "kl", "adv_gain", "seconds")


def training_curve(metrics: list[dict], bin_steps: int = CURVE_BIN) -> dict:
    """Means of CURVE_FIELDS over consecutive bins of `bin_steps` steps of metrics.jsonl (the last bin may be
    shorter); `step` is each bin's last step."""
    points = []
    for start in range(0, len(metrics), bin_steps):
        rows = metrics[start: start + bin_steps]
        point = {"step": rows[-1]["step"], "steps": len(rows)}
        for name in CURVE_FIELDS:
            values = [r[name] for r in rows if isinstance(r.get(name), (int, float))]
            if values:
                point[name] = sum(values) / len(values)
        points.append(point)
    return {"source": f"metrics.jsonl, means over bins of {bin_steps} steps", "bin_steps": bin_steps, "points": points}


def slim_results(data: dict) -> dict:
    """results.json with every episode entry cut to EPISODE_FIELDS; aggregates kept whole."""
    out = {k: data[k] for k in RESULT_KEYS if k in data}
    for name in ("successes", "failures"):
        out[name] = [{k: ep[k] for k in EPISODE_FIELDS if k in ep} for ep in data.get(name, [])]
    return out


def archive_run(run_dir: Path, dest: Path, diagnostics: dict[str, float]) -> Path:
    """Write the slim copy of one run directory to dest/<run name>/; returns that directory."""
    target = dest / run_dir.name
    target.mkdir(parents=True, exist_ok=True)
    for name in COPIED:
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, target / name)
    # eval/ (the oracle's), eval-<profile>/ (`eval --perception`) and eval-lang-<profile>/ (`eval --language`)
    for eval_dir in [run_dir / "eval", *sorted(run_dir.glob("eval-*"))]:
        for split in SPLITS:
            src = eval_dir / split
            if not (src / "results.json").is_file():
                continue
            dst = target / eval_dir.name / split
            dst.mkdir(parents=True, exist_ok=True)
            data = RunDir(src).results()
            atomic_write_text(dst / "results.json", json.dumps(slim_results(data), separators=(",", ":")) + "\n")
            for name in EVAL_COPIED:
                if (src / name).is_file():
                    shutil.copyfile(src / name, dst / name)
            _archive_subgoals(src, dst)
    if (run_dir / "metrics.jsonl").is_file():
        curve = training_curve(read_jsonl(run_dir / "metrics.jsonl"))
        atomic_write_text(target / CURVE_FILE, json.dumps(curve, separators=(",", ":")) + "\n")
    fit = read_run_fit(run_dir)
    if fit is not None:
        atomic_write_text(target / FIT_FILE, json.dumps(fit, indent=1) + "\n")
    if diagnostics:
        atomic_write_text(target / DIAGNOSTICS_FILE, json.dumps(
            {"source": "metrics.jsonl, mean over the last 10% of steps", **diagnostics}, indent=1) + "\n")
    return target


def read_archived_diagnostics(run_dir: Path) -> dict | None:
    """An archived run's MAT diagnostics (diagnostics.json, as `archive_run` wrote them), None in a run that
    is not an archive; the one reader of that file, an UnreadableFileError naming it when damaged."""
    path = run_dir / DIAGNOSTICS_FILE
    return read_json(path, "archive the run again") if path.is_file() else None


SUBGOAL_FIELDS = ("trial", "repeat_idx", "subgoal_idx", "subgoal_type", "subgoal_path_weighted_success_spl",
                  "subgoal_path_len_weight")


def _archive_subgoals(src: Path, dst: Path) -> None:
    """`eval --subgoals` results (the report's closed-loop column), entries cut to what the report reads."""
    from alfredmat.evaluate.subgoals import RESULTS_FILE, SUBDIR

    if not (src / SUBDIR / RESULTS_FILE).is_file():
        return
    data = RunDir(src / SUBDIR).results(RESULTS_FILE)
    out = {k: data[k] for k in ("results", "unscorable", "errors", "config") if k in data}
    for name in ("successes", "failures"):
        out[name] = {t: [{k: e[k] for k in SUBGOAL_FIELDS if k in e} for e in entries]
                     for t, entries in data.get(name, {}).items()}
    (dst / SUBDIR).mkdir(parents=True, exist_ok=True)
    atomic_write_text(dst / SUBDIR / RESULTS_FILE, json.dumps(out, separators=(",", ":")) + "\n")
