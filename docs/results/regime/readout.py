"""Issue 26, step 1: which vector of the frozen MiniLM should the model read, CLS or the mean over tokens?

Trains HLSM (`--perturb none`, the headline recipe) for 500 steps with each readout at seeds 0, 1, 2 (skipping
runs that have finished), then scores each checkpoint teacher-forced on whole valid_seen and valid_unseen
(subgoal-type accuracy, argument accuracy given the type, mask instance accuracy) and writes readout.csv.

    python docs/results/regime/readout.py --shards runs/shards --runs runs/readout --threads 1
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
from pathlib import Path

RECIPE = ["--lm", "minilm", "--lm-frozen", "--batch-size", "4", "--lr", "5e-4", "--perturb", "none",
          "--max-steps", "500", "--no-progress"]
READOUTS = ("cls", "mean")
SEEDS = (0, 1, 2)
FIELDS = ("type_accuracy", "argument_accuracy", "mask_instance_accuracy")


def train(shards: Path, out: Path, readout: str, seed: int, threads: int) -> None:
    """One 500-step run, unless its last checkpoint exists (then nothing)."""
    if (out / "checkpoints" / "last").is_file():
        return
    threads_env = {"OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    cmd = [sys.executable, "-m", "alfredmat", "train", "--shards", str(shards / "train"), "--out", str(out),
           "--seed", str(seed), "--lm-readout", readout, *RECIPE]
    if out.exists():
        cmd.append("--resume")
    subprocess.run(cmd, check=True, env={**os.environ, **threads_env})


def score(out: Path, shards: Path, threads: int) -> dict[str, float]:
    """Teacher-forced figures of the run's last checkpoint on both validation folds."""
    import torch

    from alfredmat.evaluate.teacher_forced import teacher_forced
    from alfredmat.train.checkpoint import load_predictor

    torch.set_num_threads(threads)
    predictor = load_predictor(str(out), "cpu")
    row: dict[str, float] = {}
    for split in ("valid_seen", "valid_unseen"):
        tf = teacher_forced(predictor, str(shards / split), show_progress=False)
        for name in FIELDS:
            row[f"{split}_{name}"] = round(getattr(tf, name), 4)
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shards", type=Path, required=True)
    p.add_argument("--runs", type=Path, required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path(__file__).with_name("readout.csv"))
    args = p.parse_args()
    rows = []
    for seed in SEEDS:
        for readout in READOUTS:
            run = args.runs / f"hlsm-{readout}-s{seed}"
            train(args.shards, run, readout, seed, args.threads)
            rows.append({"readout": readout, "seed": seed, **score(run, args.shards, args.threads)})
            print(rows[-1], flush=True)
    with args.out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


if __name__ == "__main__":
    main()
