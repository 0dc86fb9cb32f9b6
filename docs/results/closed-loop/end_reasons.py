"""How each closed-loop subgoal evaluation ended, per row, fold and subgoal type: the breakdown behind the
closed-loop SR of report.md (`eval --subgoals` episodes.jsonl of the full runs, which the slim copies do not keep).

    python docs/results/closed-loop/end_reasons.py RUN [RUN ...] --out docs/results/closed-loop

A run's row is its directory name without the seed (`hlsm-s1` → `hlsm`). Writes end_reasons.csv (one line
per row, fold, type and ending, summed over the row's seeds) and prints a Markdown table of the shares.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import re
from pathlib import Path

FOLDS = ("valid_unseen", "valid_seen")
ENDINGS = ("subgoal_done", "stop", "max_failures", "max_steps")


def count(runs: list[Path]) -> dict[tuple[str, str, str], collections.Counter]:
    """(row, fold, subgoal type) → ending → evaluations."""
    out: dict[tuple[str, str, str], collections.Counter] = collections.defaultdict(collections.Counter)
    for run in runs:
        row = re.sub(r"-s\d+$", "", run.name)
        for fold in FOLDS:
            path = run / "eval" / fold / "subgoals" / "episodes.jsonl"
            if not path.is_file():
                continue
            for line in path.read_text().splitlines():
                for sg in json.loads(line)["subgoals"]:
                    ending = "subgoal_done" if sg["success"] else sg["end_reason"]
                    out[(row, fold, sg["subgoal_type"])][ending] += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    counts = count(args.runs)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "end_reasons.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["row", "split", "subgoal", "ending", "evaluations"])
        for (row, fold, t), c in sorted(counts.items()):
            for ending, n in sorted(c.items()):
                w.writerow([row, fold, t, ending, n])
    for fold in FOLDS:
        print(f"\n{fold}: share of evaluations, %\n")
        print("| row | subgoal | evaluations | achieved | Stop before it held | 10 failed actions | step limit |")
        print("|---|---|---|---|---|---|---|")
        for (row, f, t), c in sorted(counts.items(), key=lambda kv: (kv[0][2], kv[0][0])):
            if f != fold:
                continue
            n = sum(c.values())
            other = n - sum(c[e] for e in ENDINGS)
            assert other == 0, f"{row} {fold} {t}: unknown endings {set(c) - set(ENDINGS)}"
            print(f"| {row} | {t} | {n} | " + " | ".join(f"{100 * c[e] / n:.1f}" for e in ENDINGS) + " |")


if __name__ == "__main__":
    main()
