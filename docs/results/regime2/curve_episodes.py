"""Every curve checkpoint's per-episode outcomes, small enough to commit: what survives a sitting of a curve run.

    python docs/results/regime2/curve_episodes.py runs/regime2/hlsm-s0 docs/results/regime2/curves/hlsm-s0-episodes.csv.gz

Why: a curve run's checkpoints and evaluation records live in runs/, which does not outlast the sitting, while
curve.csv keeps only each fold's means. With the per-episode outcomes a later row (MAT's curve) can be compared
checkpoint by checkpoint with trials paired and resampled together, or on the same subset of episodes (`--every`)
if its evaluations have to be cheaper. Reads RUN/curve/step_N/valid_{seen,unseen}/episodes.jsonl (one line per
episode, written by `alfredmat curve`) and writes one CSV row per checkpoint, fold and episode.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import sys
from pathlib import Path

COLUMNS = ["step", "split", "trial", "repeat_idx", "type", "success", "completed_goal_conditions",
           "total_goal_conditions", "path_len", "expert_len", "end_reason"]


def rows(run: Path):
    """(step, split, episode record) for every evaluated checkpoint, in step order."""
    for step_dir in sorted((run / "curve").glob("step_*")):
        step = int(step_dir.name.split("_")[1])
        for split in ("valid_seen", "valid_unseen"):
            path = step_dir / split / "episodes.jsonl"
            if not path.is_file():
                continue
            for line in path.read_text().splitlines():
                if line.strip():
                    yield step, split, json.loads(line)


def main() -> None:
    run, out = Path(sys.argv[1]), Path(sys.argv[2])
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(COLUMNS)
    count = 0
    for step, split, rec in rows(run):
        writer.writerow([step, split, rec["trial"], rec["repeat_idx"], rec["type"], int(rec["success"]),
                         rec["completed_goal_conditions"], rec["total_goal_conditions"], rec["path_len"],
                         rec["expert_len"], rec["end_reason"]])
        count += 1
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with gzip.GzipFile(tmp, "wb", mtime=0) as f:
        f.write(buf.getvalue().encode())
    tmp.replace(out)
    print(f"{out}: {count} episode rows")


if __name__ == "__main__":
    main()
