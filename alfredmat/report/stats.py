"""The report's tables: `Row` (one condition's statistics on every split) and `Report` (everything the
renderers print), filled by `row_stats` from the bootstrap (report/bootstrap.py), the seed-level tests and
Holm's adjustment (report/significance.py) and the detectable difference (report/detectable.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from alfredmat.alfred.vocab import INTERACTIONS, TASK_TYPES
from alfredmat.condition import Condition
from alfredmat.report.bootstrap import Cell, Draws, cells_of, paired_delta
from alfredmat.report.detectable import Detectable, detectables
from alfredmat.report.runs import DIAGNOSTICS, Run
from alfredmat.report.significance import SeedTest, adjust_family, seed_tests


@dataclass
class Row:
    """One Table-3 row."""

    condition: Condition
    runs: list[Run]
    cells: dict[str, dict[str, Cell]]  # split → metric → cell
    delta: dict[str, dict[str, tuple[float, float, float, float]]]  # split → SR/GC → difference vs baseline
    f1: dict[str, float]
    f1_support: dict[str, int]
    sr_by_type: dict[str, float]
    f1_std: dict[str, float] = field(default_factory=dict)  # over seeds (0 with one seed)
    detectable: dict[str, dict[str, Detectable]] = field(default_factory=dict)  # split → SR/GC → vs baseline
    seed_test: dict[str, dict[str, SeedTest]] = field(default_factory=dict)  # split → SR/GC → vs baseline
    # split → SR/GC → Holm-adjusted (bootstrap p, seed-test p) over the table's family; absent for the primary
    adjusted: dict[str, dict[str, tuple[float, float | None]]] = field(default_factory=dict)


@dataclass
class Report:
    """Everything the renderers print."""

    rows: list[Row]
    episodes: dict[str, int]
    best: dict[tuple[str, str], set[Condition]]  # every row whose mean ties the column's best
    shared: dict[str, str] = field(default_factory=dict)  # settings every run has in common
    varying: list[str] = field(default_factory=list)  # settings that differ beyond row and seed
    skipped: list[str] = field(default_factory=list)  # "DIR: reason" for run directories left out
    robustness: Any = None  # robustness.Robustness, set by build_report: the rows under perception noise, if any
    language: Any = None  # the same table over the language profiles (report/language.py), if any
    gaps: Any = None  # gaps.Gaps: seen − unseen and fit − valid per row, when both folds were evaluated
    closed_loop: dict = field(default_factory=dict)  # split → its closed-loop table (report/subgoals.py), if any
    baseline: str = ""  # the label of the row every Δ and MDD is against ("" when there is none)
    primary: tuple[Condition, str, str] | None = None  # the declared primary comparison: (row, split, metric)
    family_size: int = 0  # the comparisons of Table 3 adjusted together (all but the primary)
    trials: dict[str, int] = field(default_factory=dict)  # split → the trials of its common episodes

    def is_primary(self, row: Row, split: str, metric: str) -> bool:
        """Whether (row, split, metric) is the declared primary comparison, which Holm's family leaves out."""
        return self.primary == (row.condition, split, metric)


def row_stats(cond: Condition, runs: list[Run], base: list[Run] | None, splits: list[str], keys: dict,
              draws: dict[str, Draws]) -> Row:
    """One row's statistics: its runs (the seeds of one condition) on the common episodes `keys`."""
    cells, delta, detectable, tests = {}, {}, {}, {}
    for s in splits:
        if s not in draws:
            continue
        cells[s] = cells_of(runs, s, keys[s], draws[s])
        if base is not None and base is not runs:
            delta[s] = paired_delta(runs, base, s, keys[s], draws[s])
            detectable[s] = detectables(runs, base, s, keys[s])
            tests[s] = seed_tests(runs, base, s, keys[s])
    f1_split = per_type_split(splits)
    f1: dict[str, float] = {}
    f1_std: dict[str, float] = {}
    support: dict[str, int] = {}
    sr_type: dict[str, float] = {}
    if f1_split:
        outs = [r.splits[f1_split] for r in runs]
        for t in INTERACTIONS:
            vals = [o.f1[t] for o in outs if t in o.f1]
            if vals:
                f1[t] = float(np.mean(vals))
                f1_std[t] = float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0
                support[t] = outs[0].f1_support.get(t, 0)
        for tt in TASK_TYPES:
            ks = [k for k in keys[f1_split] if outs[0].task_type.get(k) == tt]
            if ks:
                sr_type[tt] = float(np.mean([[o.success[k] for k in ks] for o in outs]))
    return Row(cond, runs, cells, delta, f1, support, sr_type, f1_std, detectable, tests)



def adjust_rows(rows: list[Row], primary: tuple[Condition, str, str] | None) -> int:
    """Fill each row's `adjusted` over Table 3's family (every Δ but the primary's); returns its size."""
    comps, tests = {}, {}
    for i, r in enumerate(rows):
        for s, metrics in r.delta.items():
            for m, d in metrics.items():
                if primary != (r.condition, s, m):
                    comps[(i, s, m)] = d
                    tests[(i, s, m)] = r.seed_test.get(s, {}).get(m)
    for (i, s, m), adj in adjust_family(comps, tests).items():
        rows[i].adjusted.setdefault(s, {})[m] = adj
    return len(comps)


def per_type_split(splits) -> str | None:
    """The split of the per-type tables (F1, SR per task type): valid unseen when the runs have it."""
    return "valid_unseen" if "valid_unseen" in splits else next(iter(splits), None)


def row_diagnostics(row: Row) -> dict[str, float]:
    """The row's MAT diagnostics: each run's mean over its last 10% of steps, averaged over its seeds."""
    runs = [r.diagnostics for r in row.runs if r.diagnostics]
    return {k: float(np.mean([d[k] for d in runs])) for k in DIAGNOSTICS} if runs else {}
