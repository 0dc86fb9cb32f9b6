"""The robustness table: each row's SR / GC under each perception profile.

A run's oracle evaluation is `eval/<split>/results.json`, its evaluation under profile P
`eval-P/<split>/results.json` (`alfredmat eval --perception P`, or `alfredmat grid --eval-perception ...`).
For every row and profile the runs' seeds give mean ± std and the seed-paired difference to the HLSM
baseline at the same profile (the statistics of the main table, on the episodes every run at that profile
has); the measured noise of each profile (results.json's `perception`) is kept beside, so that a table is
never read without what its noise did.

"Does MAT degrade more gracefully than HLSM?" is a difference of differences, asked directly: each row's
*loss* to a profile (oracle − P, episode by episode on the same episodes and seeds) and the difference of
that loss to the baseline's (negative = the row loses less than HLSM), with the statistics of the main
table applied to the per-episode losses. Rendered by `render`, drawn by `plots`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from alfredmat.alfred.perception import PROFILE_ORDER
from alfredmat.evaluate.records import RESULTS_FILE
from alfredmat.report.bootstrap import Cell, boot_draws, cells_of, paired_delta
from alfredmat.report.runs import SPLITS, Run, SplitOutcome, profile_dirs, read_results, read_results_file
from alfredmat.report.significance import SeedTest, adjust_family, seed_tests
from alfredmat.report.stats import Report, Row

NOISE_KEYS = ("missed_fraction", "confused_fraction", "spurious_per_episode", "depth_shift_m_mean")


@dataclass
class Robustness:
    """Per split, profile and row: the cells (SR, GC) and the difference to the baseline."""

    profiles: list[str]
    splits: list[str]
    cells: dict[tuple[str, str, int], dict[str, Cell]]  # (split, profile, row index) → metric → cell
    delta: dict[tuple[str, str, int], dict[str, tuple[float, float, float, float]]]
    episodes: dict[tuple[str, str], int]  # (split, profile) → common episodes
    noise: dict[str, dict[str, float]]  # profile → measured noise (mean over the runs' results.json)
    rows: list[Row]
    # (split, profile, row index) → metric → the row's loss to the noise, oracle − profile (profiles ≠ oracle)
    loss: dict[tuple[str, str, int], dict[str, Cell]] = field(default_factory=dict)
    # ... → metric → the row's loss − the baseline's loss: Δ, 95% interval, p (negative: degrades less)
    loss_delta: dict[tuple[str, str, int], dict[str, tuple[float, float, float, float]]] = field(default_factory=dict)
    # the seed-level tests of `delta` and `loss_delta`, and their Holm-adjusted (bootstrap p, seed p): each
    # split's Δ table is one family, each split's Δ-loss table another
    seed: dict[tuple[str, str, int], dict[str, SeedTest]] = field(default_factory=dict)
    loss_seed: dict[tuple[str, str, int], dict[str, SeedTest]] = field(default_factory=dict)
    adjusted: dict[tuple[str, str, int], dict[str, tuple[float, float | None]]] = field(default_factory=dict)
    loss_adjusted: dict[tuple[str, str, int], dict[str, tuple[float, float | None]]] = field(default_factory=dict)

    def family_size(self, split: str, loss: bool = False) -> int:
        """How many comparisons one table (a split's Δ, or its Δ loss) adjusts together."""
        deltas = self.loss_delta if loss else self.delta
        return sum(len(v) for k, v in deltas.items() if k[0] == split)


def _order(names: set[str], order: Sequence[str] = PROFILE_ORDER) -> list[str]:
    return [p for p in order if p in names] + sorted(names - set(order))


def build_robustness(rep: Report, dirs: Callable[[str], dict[str, Path]] = profile_dirs,
                     order: Sequence[str] = PROFILE_ORDER, reference: str = "oracle") -> Robustness | None:
    """The robustness table of a built report; None when no run was evaluated under a noisy profile.

    `dirs` maps a run directory to its evaluations by profile, `reference` naming eval/ (the rows' own
    outcomes); the language table (report/language.py) is the same table over the language profiles."""
    found: dict[tuple[int, int], dict[str, Path]] = {}
    for i, row in enumerate(rep.rows):
        for j, r in enumerate(row.runs):
            found[(i, j)] = dirs(r.path)
    # a profile counts once one of its evaluations has finished (one still running has no results.json yet)
    names = {p for d in found.values() for p, path in d.items()
             if any((path / s / RESULTS_FILE).is_file() for s in SPLITS)}
    if names <= {reference}:
        return None
    profiles = _order(names, order)
    splits = [s for s in SPLITS if s in rep.episodes]
    rob = Robustness(profiles, splits, {}, {}, {}, {}, rep.rows)
    base_i = next((i for i, row in enumerate(rep.rows) if row.condition.baseline), None)
    for prof in profiles:
        rob.noise[prof] = _measured_noise([d[prof] for d in found.values() if prof in d], splits)
        for split in splits:
            runs = {i: _at(row.runs, [found[(i, j)] for j in range(len(row.runs))], prof, split)
                    for i, row in enumerate(rep.rows)}
            runs = {i: rs for i, rs in runs.items() if rs}
            if not runs:
                continue
            keys = sorted(set.intersection(*(set(r.splits[split].success) for rs in runs.values() for r in rs)))
            if not keys:
                continue
            draws = boot_draws(keys)
            rob.episodes[(split, prof)] = len(keys)
            for i, rs in runs.items():
                rob.cells[(split, prof, i)] = cells_of(rs, split, keys, draws)
                if base_i is not None and base_i in runs and i != base_i:
                    rob.delta[(split, prof, i)] = paired_delta(rs, runs[base_i], split, keys, draws)
                    rob.seed[(split, prof, i)] = seed_tests(rs, runs[base_i], split, keys)
            if prof != reference:
                _add_losses(rob, split, prof, runs, keys, base_i)
    for split in splits:
        for deltas, tests, adjusted in ((rob.delta, rob.seed, rob.adjusted),
                                        (rob.loss_delta, rob.loss_seed, rob.loss_adjusted)):
            comps = {(k, m): d for k, v in deltas.items() if k[0] == split for m, d in v.items()}
            found = {(k, m): tests.get(k, {}).get(m) for k, m in comps}
            for (k, m), adj in adjust_family(comps, found).items():
                adjusted.setdefault(k, {})[m] = adj
    return rob


def _add_losses(rob: Robustness, split: str, prof: str, noisy: dict[int, list[Run]], keys: list,
                base_i: int | None) -> None:
    """Each row's loss to `prof` and its difference to the baseline's, on the episodes that every run has
    under both the oracle and `prof`."""
    oracle = {i: rob.rows[i].runs for i in noisy}
    keys = [k for k in keys if all(k in r.splits[split].success for rs in oracle.values() for r in rs)]
    if not keys:
        return
    draws = boot_draws(keys)
    lost = {i: loss_runs(oracle[i], rs, split, keys) for i, rs in noisy.items()}
    for i, rs in lost.items():
        rob.loss[(split, prof, i)] = cells_of(rs, split, keys, draws)
        if base_i is not None and base_i in lost and i != base_i:
            rob.loss_delta[(split, prof, i)] = paired_delta(rs, lost[base_i], split, keys, draws)
            rob.loss_seed[(split, prof, i)] = seed_tests(rs, lost[base_i], split, keys)


def loss_runs(oracle: list[Run], noisy: list[Run], split: str, keys: list) -> list[Run]:
    """Runs whose outcome on each episode is what the noise took away (oracle − noisy, per seed): their
    SR is the success rate lost, their GC the goal conditions lost over the same totals."""
    by_seed = {r.seed: r for r in noisy}
    out = []
    for r in oracle:
        o, n = r.splits[split], by_seed[r.seed].splits[split]
        out.append(replace(r, splits={split: SplitOutcome(
            success={k: o.success[k] - n.success[k] for k in keys},
            completed={k: o.completed[k] - n.completed[k] for k in keys},
            total={k: o.total[k] for k in keys}, task_type={})}))
    return out


def _at(runs: list[Run], dirs: list[dict[str, Path]], prof: str, split: str) -> list[Run]:
    """The row's runs with their outcomes under `prof` (all seeds, or none when one lacks it)."""
    out = []
    for r, d in zip(runs, dirs):
        res = d.get(prof, Path("/nonexistent")) / split / "results.json"
        if not res.is_file():
            return []
        out.append(replace(r, splits={split: read_results(res)}))
    return out


def _measured_noise(dirs: list[Path], splits: list[str]) -> dict[str, float]:
    """What the profile's noise did, averaged over its evaluations' results.json `perception` totals."""
    vals: dict[str, list[float]] = {k: [] for k in NOISE_KEYS}
    for d in dirs:
        for split in splits:
            f = d / split / "results.json"
            if not f.is_file():
                continue
            totals = (read_results_file(f).get("perception") or {}).get("totals") or {}
            for k in NOISE_KEYS:
                if k in totals:
                    vals[k].append(float(totals[k]))
    return {k: float(np.mean(v)) for k, v in vals.items() if v}


