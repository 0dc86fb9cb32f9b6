"""The closed-loop column of the Table 4 analog: ALFRED's subgoal evaluation (`eval --subgoals`) per subgoal
type, SR and SR-PLW beside the teacher-forced F1, for the rows whose runs were evaluated in that mode.

F1 says whether the next subgoal was *named* right with the true history and map; the closed-loop SR says
whether the agent *achieved* it alone after the expert's replay up to it. Intervals as in Table 3: mean ±
std over seeds [95% bootstrap interval], seeds and trials resampled (a trial's annotations and subgoals
together: they share the scene and the plan, so they do not vary independently).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from alfredmat.evaluate.records import RunDir
from alfredmat.evaluate.subgoals import RESULTS_FILE, SUBDIR
from alfredmat.sim.subgoal_eval import ALFRED_SUBGOALS

BOOTSTRAP = 2000
# the Table 4 (HLSM) type whose F1 sits beside an ALFRED subgoal type; the others have no single HLSM type
F1_TYPE = {"PickupObject": "PickupObject", "PutObject": "PutObject", "OpenObject": "OpenObject",
           "CloseObject": "CloseObject", "ToggleObject": "ToggleObjectOn", "SliceObject": "SliceObject"}

Key = tuple[str, int, int]  # (trial, repeat_idx, subgoal_idx)


@dataclass(frozen=True)
class SubgoalOutcome:
    """One evaluated subgoal of one run: success, ALFRED's weighted success (spl × L*) and weight L*."""

    success: float
    weighted: float
    weight: float


def read_subgoal_results(eval_dir: Path) -> dict[str, dict[Key, SubgoalOutcome]]:
    """type → key → outcome from EVAL_DIR/subgoals/subgoal_results.json; {} when the run has none."""
    if not (eval_dir / SUBDIR / RESULTS_FILE).is_file():
        return {}
    data = RunDir(eval_dir / SUBDIR).results(RESULTS_FILE)  # an UnreadableFileError naming it when damaged
    out: dict[str, dict[Key, SubgoalOutcome]] = {}
    for name, ok in (("successes", 1.0), ("failures", 0.0)):
        for t, entries in data.get(name, {}).items():
            for e in entries:
                key = (str(e["trial"]), int(e["repeat_idx"]), int(e["subgoal_idx"]))
                out.setdefault(t, {})[key] = SubgoalOutcome(ok, float(e["subgoal_path_weighted_success_spl"]),
                                                            float(e["subgoal_path_len_weight"]))
    return out


@dataclass(frozen=True)
class ClosedLoopCell:
    """SR or SR-PLW of one row and type: mean and std over seeds, bootstrap interval, evaluations."""

    mean: float
    std: float
    lo: float
    hi: float
    evals: int
    n_seeds: int

    def text(self) -> str:
        """`mean ± std [lo, hi]` in percent (no ± with one seed)."""
        spread = f" ± {100 * self.std:.1f}" if self.n_seeds > 1 else ""
        return f"{100 * self.mean:.1f}{spread} [{100 * self.lo:.1f}, {100 * self.hi:.1f}]"


def closed_loop_cells(per_run: list[dict[Key, SubgoalOutcome]], keys: list[Key],
                      seed: int = 0) -> tuple[ClosedLoopCell, ClosedLoopCell]:
    """(SR, SR-PLW) over the runs (seeds) on the common subgoals `keys`: each run's ALFRED figure (SR the
    share achieved, SR-PLW Σ spl·L* / Σ L*), mean and std over runs; the interval resamples runs and trials."""
    s = np.array([[r[k].success for k in keys] for r in per_run])
    num = np.array([[r[k].weighted for k in keys] for r in per_run])
    w = np.array([per_run[0][k].weight for k in keys])  # the expert's length: the same in every run
    trials = sorted({k[0] for k in keys})
    of = np.array([trials.index(k[0]) for k in keys])
    sr_runs = s.mean(1)
    plw_runs = num.sum(1) / w.sum() if w.sum() else np.zeros(len(per_run))
    # per trial sums, so that a trial resampled carries all of its subgoals
    s_t = np.stack([np.bincount(of, s[i], len(trials)) for i in range(len(per_run))])
    n_t = np.bincount(of, minlength=len(trials)).astype(float)
    num_t = np.stack([np.bincount(of, num[i], len(trials)) for i in range(len(per_run))])
    w_t = np.bincount(of, w, len(trials))
    rng = np.random.default_rng(seed)
    runs_b = rng.integers(0, len(per_run), size=(BOOTSTRAP, len(per_run)))
    trials_b = rng.integers(0, len(trials), size=(BOOTSTRAP, len(trials)))
    sr_b, plw_b = np.empty(BOOTSTRAP), np.empty(BOOTSTRAP)
    for b in range(BOOTSTRAP):
        sel, tb = runs_b[b], trials_b[b]
        sr_b[b] = s_t[sel][:, tb].sum() / (n_t[tb].sum() * len(sel))
        ww = w_t[tb].sum() * len(sel)
        plw_b[b] = num_t[sel][:, tb].sum() / ww if ww else 0.0
    n = len(per_run)

    def cell(v: np.ndarray, boot: np.ndarray) -> ClosedLoopCell:
        lo, hi = np.percentile(boot, [2.5, 97.5])
        return ClosedLoopCell(float(v.mean()), float(np.std(v, ddof=1)) if n > 1 else 0.0, float(lo), float(hi),
                              len(keys), n)

    return cell(sr_runs, sr_b), cell(plw_runs, plw_b)


def closed_loop_table(rows: list, split: str) -> list[tuple[object, str, float | None, ClosedLoopCell, ClosedLoopCell]]:
    """(row, subgoal type, F1 or None, SR, SR-PLW) for every row whose runs all have subgoal results on `split`,
    per type with evaluations, on the subgoals every such run evaluated. F1 is the teacher-forced F1 on the
    same fold (mean over the runs that have it)."""
    ready = [r for r in rows if r.runs and all(run.splits[split].subgoals for run in r.runs)]
    out = []
    for t in ALFRED_SUBGOALS:
        sets = [set(run.splits[split].subgoals.get(t, {})) for r in ready for run in r.runs]
        keys = sorted(set.intersection(*sets)) if sets else []
        if not keys:
            continue
        for r in ready:
            sr, plw = closed_loop_cells([run.splits[split].subgoals[t] for run in r.runs], keys)
            f1s = [run.splits[split].f1[F1_TYPE[t]] for run in r.runs if F1_TYPE.get(t) in run.splits[split].f1]
            out.append((r, t, float(np.mean(f1s)) if f1s else None, sr, plw))
    return out


def closed_loop_tables(rows: list) -> dict[str, list]:
    """Each fold's closed-loop table (`closed_loop_table`), valid unseen first (the fold of the per-type tables),
    folds without one left out; built once per report (each cell is a bootstrap) and read by every renderer."""
    present = {s for r in rows for run in r.runs for s, o in run.splits.items() if o.subgoals}
    tables = {s: closed_loop_table(rows, s) for s in ("valid_unseen", "valid_seen") if s in present}
    return {s: table for s, table in tables.items() if table}


def render_closed_loop(table: list, split_name: str) -> str:
    """The markdown section of one fold's table; '' when it is empty."""
    if not table:
        return ""
    buf = io.StringIO()
    buf.write(f"\n### Table 4 analog, closed loop: ALFRED's subgoal evaluation ({split_name}, %)\n\n"
              "`eval --subgoals`: the expert replays the plan up to subgoal k, the agent alone must achieve k (ALFRED's "
              "test of that subgoal); SR = share achieved, SR-PLW = ALFRED's path-length-weighted SR. Mean ± std over "
              "seeds [95% bootstrap interval, seeds and trials resampled]; F1 = the teacher-forced F1 on this fold of "
              "the HLSM type that names it (ToggleObject: ToggleObjectOn), mean over seeds. Descriptive: no difference "
              "is tested here.\n\n")
    buf.write("| method | seeds | subgoal | F1 (named right) | closed-loop SR (achieved) | SR-PLW | evaluations |\n"
              "|---|---|---|---|---|---|---|\n")
    for row, t, f1, sr, plw in table:
        buf.write(f"| {row.condition.label} | {sr.n_seeds} | {t} | {'—' if f1 is None else f'{f1:.3f}'} | {sr.text()} "
                  f"| {plw.text()} | {sr.evals} |\n")
    return buf.getvalue()


def render_closed_loop_csv(tables: dict[str, list]) -> str:
    """closed_loop.csv: one line per (row, fold, subgoal type); fractions, not percent; '' when no table."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "perturb", "optimizer", "alpha", "impl", "seeds", "split", "subgoal", "f1", "sr", "sr_std",
                "sr_lo", "sr_hi", "sr_plw", "sr_plw_std", "sr_plw_lo", "sr_plw_hi", "evaluations"])
    for split, table in tables.items():
        for row, t, f1, sr, plw in table:
            c = row.condition
            w.writerow([c.label, c.perturb, c.optimizer, c.alpha, c.impl, sr.n_seeds, split, t,
                        "" if f1 is None else f"{f1:.6f}",
                        *(f"{x:.6f}" for x in (sr.mean, sr.std, sr.lo, sr.hi, plw.mean, plw.std, plw.lo, plw.hi)),
                        sr.evals])
    return buf.getvalue() if tables else ""
