"""Summarise calibration runs: MAT diagnostics and step time from metrics.jsonl, teacher-forced accuracy.

    python docs/results/epsilon/measure.py --shards SHARDS/valid_unseen RUN [RUN ...]

Prints one Markdown row per run: the mean over the last 10% of steps of delta_ratio_l/g/s, adv_gain and
kl (alfredmat.report.read_diagnostics), the median step time, and the teacher-forced type and argument
accuracy of the run's last checkpoint on the given split (alfredmat.evaluate.teacher_forced).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import torch

from alfredmat.evaluate.teacher_forced import teacher_forced
from alfredmat.report import read_diagnostics
from alfredmat.train import load_predictor


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shards", required=True, help="split directory for the teacher-forced accuracy")
    ap.add_argument("runs", nargs="+")
    args = ap.parse_args()
    torch.manual_seed(0)
    print("| run | steps | δ_l/φ_l | δ_g/φ_g | δ_s/φ_s | adv_gain | kl | s/step (median) | TF type acc | TF arg acc |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run in args.runs:
        rows = [json.loads(line) for line in (Path(run) / "metrics.jsonl").read_text().splitlines() if line.strip()]
        d = read_diagnostics(Path(run) / "metrics.jsonl")
        tf = teacher_forced(load_predictor(run), args.shards, show_progress=False)
        cells = [f"{d[k]:.3g}" for k in ("delta_ratio_l", "delta_ratio_g", "delta_ratio_s", "adv_gain", "kl")]
        sec = statistics.median(r["seconds"] for r in rows)
        print(f"| {Path(run).name} | {len(rows)} | " + " | ".join(cells)
              + f" | {sec:.3f} | {tf.type_accuracy:.3f} | {tf.argument_accuracy:.3f} |", flush=True)


if __name__ == "__main__":
    main()
