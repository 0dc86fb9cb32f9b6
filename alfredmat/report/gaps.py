"""Generalisation gaps per row, the quantities a regulariser is meant to shrink.

- **valid_seen − valid_unseen** closed-loop SR and GC of the same models, with a bootstrap interval
  (`bootstrap.fold_gap`: seeds drawn once for both folds, each fold's trials drawn on their own), and the row's
  gap minus the baseline's with its interval and p: does the row narrow the gap?
- **fit − valid**: teacher-forced subgoal-type and argument accuracy on training annotations (the fit that
  `alfredmat curve` scores, RUN/curve/<checkpoint>/fit.json) minus the same on each fold, the per-seed values
  and a t interval over seeds only: evaluations store teacher-forced figures as fold totals, so trials
  cannot be resampled for them.

The Δ-gap comparisons of a table are one family, Holm-adjusted together (the report says how many).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from alfredmat.report.bootstrap import Draws, fold_gap
from alfredmat.report.runs import Run
from alfredmat.report.significance import holm, seed_test

FOLDS = ("valid_seen", "valid_unseen")
FIT_MEASURES = {"type": "type_accuracy", "argument": "argument_accuracy"}


@dataclass
class GapRow:
    """One row's gaps."""

    label: str
    seeds: list[int]
    folds: dict[str, tuple[float, float, float]]  # SR/GC → (seen − unseen, lo, hi)
    vs_base: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)  # (Δ gap, lo, hi, p)
    adjusted: dict[str, float] = field(default_factory=dict)  # SR/GC → Holm-adjusted p of Δ gap
    # "type vs valid_unseen" → (mean of fit − valid over seeds, lo, hi, seeds scored); lo, hi NaN with one seed
    fit: dict[str, tuple[float, float, float, int]] = field(default_factory=dict)
    fit_values: dict[str, float] = field(default_factory=dict)  # "type fit", "type valid_unseen", ...: seed means


@dataclass
class Gaps:
    """The gaps table: one GapRow per row of Table 3, against `baseline`."""

    rows: list[GapRow]
    baseline: str
    family_size: int  # Δ-gap comparisons adjusted together


def fit_gaps(runs: list[Run]) -> tuple[dict[str, tuple[float, float, float, int]], dict[str, float]]:
    """fit − valid per measure and fold over the runs whose fit was scored, and the seed means behind them."""
    scored = [r for r in runs if r.fit]
    gaps, values = {}, {}
    for name, key in FIT_MEASURES.items():
        fit = np.array([r.fit[key] for r in scored if key in r.fit])
        if len(fit) != len(scored) or not len(fit):
            continue
        values[f"{name} fit"] = float(fit.mean())
        for fold in FOLDS:
            valid = np.array([r.splits[fold].teacher_forced.get(key, np.nan) for r in scored])
            if np.isnan(valid).any():
                continue
            values[f"{name} {fold}"] = float(valid.mean())
            test = seed_test(fit, valid, paired=True)
            mean = float((fit - valid).mean())
            lo, hi = (test.lo, test.hi) if test is not None else (float("nan"), float("nan"))  # one seed: none
            gaps[f"{name} vs {fold}"] = (mean, lo, hi, len(fit))
    return gaps, values


def build_gaps(groups: list[tuple[str, list[Run]]], base: list[Run] | None, baseline: str,
               keys: dict[str, list], draws: dict[str, Draws]) -> Gaps | None:
    """The gaps of each (label, runs) row; None unless both folds were evaluated."""
    if not all(f in draws for f in FOLDS):
        return None
    rows = []
    for label, runs in groups:
        folds, vs_base = fold_gap(runs, base, keys, draws, FOLDS)
        fit, values = fit_gaps(runs)
        rows.append(GapRow(label, sorted(r.seed for r in runs), folds, vs_base, fit=fit, fit_values=values))
    family = [(i, m) for i, row in enumerate(rows) for m in row.vs_base]
    for (i, m), p in zip(family, holm([rows[i].vs_base[m][3] for i, m in family])):
        rows[i].adjusted[m] = p
    return Gaps(rows, baseline, len(family))
