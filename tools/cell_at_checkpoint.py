"""A report-ready run directory made from one checkpoint of a longer run and that checkpoint's curve evaluations.

    python tools/cell_at_checkpoint.py --run runs/regime/hlsm-s0 --step 21024 --out runs/regime-s0/hlsm-s0

Why: the regime's seed-0 cells at the budget are its 6-epoch curve runs' checkpoints at the budget (nothing in
training but where it stops depends on `epochs`: tests/test_train.py,
test_a_longer_runs_checkpoint_at_epoch_e_is_an_e_epoch_runs_final), and `alfredmat curve` has already evaluated
them on whole folds. The report reads a run as config.toml + eval/<split>/ + metrics.jsonl, so OUT gets:

- config.toml: the run's, with `epochs` set to STEP's epoch (STEP must end an epoch) and `max_steps` 0, i.e. the
  configuration that trains exactly to STEP;
- metrics.jsonl: the run's lines up to STEP, one per step (a resumed run repeats the steps after the
  checkpoint it resumed from; the later line, the one that led to STEP, is kept): MAT's diagnostics;
- checkpoints/step_N (a link to the run's) and checkpoints/last; eval/<split>/ copied from
  RUN/curve/step_N/<split>/; curve/step_N/fit.json copied (the fit the gaps read);
- derived.json: where it came from.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tomllib
from pathlib import Path

import tomli_w

from alfredmat.evaluate.curve import CURVE_DIR, FIT_FILE, SPLITS, steps_per_epoch, training_config
from alfredmat.util.io import atomic_write_text


def metrics_up_to(path: Path, step: int) -> list[str]:
    """metrics.jsonl's lines with step ≤ `step`, the last line of each step, in step order."""
    by_step: dict[int, str] = {}
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill
        if isinstance(row, dict) and isinstance(row.get("step"), int) and row["step"] <= step:
            by_step[row["step"]] = line
    return [by_step[s] for s in sorted(by_step)]


def make_cell(run: Path, step: int, out: Path) -> Path:
    """Write OUT (see the module docstring); refuses a STEP that does not end an epoch or was not evaluated."""
    name = f"step_{step:08d}"
    ckpt, evals = run / "checkpoints" / name, run / CURVE_DIR / name
    per_epoch = steps_per_epoch(run, Path(training_config(run).data.shards))
    if step % per_epoch:
        raise SystemExit(f"{run}: step {step} is not the end of an epoch ({per_epoch} steps each)")
    missing = [p for p in (ckpt / "checkpoint.pt", *(evals / s / "results.json" for s in SPLITS)) if not p.is_file()]
    if missing:
        raise SystemExit(f"{missing[0]}: missing (train to the step and run `alfredmat curve --run {run}` first)")
    if out.exists():
        raise SystemExit(f"{out}: exists; remove it to make the cell again")
    out.mkdir(parents=True)
    raw = tomllib.loads((run / "config.toml").read_text())
    raw.update({"epochs": step // per_epoch, "max_steps": 0, "out": str(out)})
    atomic_write_text(out / "config.toml", tomli_w.dumps(raw))
    atomic_write_text(out / "metrics.jsonl", "\n".join(metrics_up_to(run / "metrics.jsonl", step)) + "\n")
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / name).symlink_to(ckpt.resolve(), target_is_directory=True)
    atomic_write_text(out / "checkpoints" / "last", name + "\n")
    for split in SPLITS:
        shutil.copytree(evals / split, out / "eval" / split, ignore=shutil.ignore_patterns("states", "observations"))
    if (evals / FIT_FILE).is_file():
        (out / CURVE_DIR / name).mkdir(parents=True)
        shutil.copyfile(evals / FIT_FILE, out / CURVE_DIR / name / FIT_FILE)
    atomic_write_text(out / "derived.json", json.dumps(
        {"from_run": str(run), "step": step, "epochs": step // per_epoch, "evaluations": str(evals),
         "made_by": "tools/cell_at_checkpoint.py"}, indent=1) + "\n")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="the longer training run")
    parser.add_argument("--step", type=int, required=True, help="its checkpoint (the end of an epoch)")
    parser.add_argument("--out", type=Path, required=True, help="the cell directory to write")
    args = parser.parse_args()
    print(make_cell(args.run, args.step, args.out))


if __name__ == "__main__":
    main()
