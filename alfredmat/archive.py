"""`alfredmat report --archive DIR`: slim copies of run directories that `alfredmat report` reads like
the originals, small enough to commit next to a results page.

A grid cell's directory holds checkpoints (MB each), a per-step metrics.jsonl (~1.5 MB at 2,000
steps) and per-episode records; the report needs only each episode's outcome, the F1 tables, the
configs, MAT's diagnostics over the last tenth of training and, for evaluations under perception
noise (eval-<profile>/), the same per profile with its measured noise totals. The archive keeps exactly those
(episode entries cut to the fields the report reads, the diagnostics as computed from the full
metrics.jsonl), about 0.1 MB per split, so a results page can be rebuilt from the repository.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from alfredmat.util.io import atomic_write_text

SPLITS = ("valid_seen", "valid_unseen")
EPISODE_FIELDS = ("trial", "repeat_idx", "type", "completed_goal_conditions", "total_goal_conditions")
RESULT_KEYS = ("results", "per_subgoal_f1", "errors", "config", "teacher_forced", "perception")
COPIED = ("config.toml", "cell.json", "run.json")
EVAL_COPIED = ("f1.json", "config.toml", "run.json")
DIAGNOSTICS_FILE = "diagnostics.json"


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
    # eval/ (the oracle's) and eval-<profile>/ (`eval --perception`), each laid out as the original
    for eval_dir in [run_dir / "eval", *sorted(run_dir.glob("eval-*"))]:
        for split in SPLITS:
            src = eval_dir / split
            if not (src / "results.json").is_file():
                continue
            dst = target / eval_dir.name / split
            dst.mkdir(parents=True, exist_ok=True)
            data = json.loads((src / "results.json").read_text())
            atomic_write_text(dst / "results.json", json.dumps(slim_results(data), separators=(",", ":")) + "\n")
            for name in EVAL_COPIED:
                if (src / name).is_file():
                    shutil.copyfile(src / name, dst / name)
    if diagnostics:
        atomic_write_text(target / DIAGNOSTICS_FILE, json.dumps(
            {"source": "metrics.jsonl, mean over the last 10% of steps", **diagnostics}, indent=1) + "\n")
    return target
