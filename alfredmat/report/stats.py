"""The report's statistics: per row and split, mean ± std over seeds with a bootstrap interval over seeds
and episodes, the paired difference to the baseline, and the smallest difference the design could
detect; `Row` and `Report` are the tables they fill.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any

import numpy as np

from alfredmat.alfred.vocab import INTERACTIONS, TASK_TYPES
from alfredmat.condition import Condition
from alfredmat.report.runs import DIAGNOSTICS, Run

BOOTSTRAP = 2000
LEVEL, POWER = 0.05, 0.80  # the detectable difference: two-sided test at p < LEVEL, detected with probability POWER


def _episode_matrix(runs: list[Run], split: str, keys: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(seeds × episodes) success, completed and total arrays on a common episode list."""
    s = np.array([[r.splits[split].success[k] for k in keys] for r in runs])
    c = np.array([[r.splits[split].completed[k] for k in keys] for r in runs])
    t = np.array([[r.splits[split].total[k] for k in keys] for r in runs])
    return s, c, t


def boot_indices(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n, size=(BOOTSTRAP, n))


def _resampled(m: np.ndarray, idx: np.ndarray, stream: int) -> np.ndarray:
    """(replicates × episodes): each replicate draws the seeds with replacement, averages each
    episode over them, then takes the replicate's episode draw `idx`.

    Resampling both levels makes an interval cover the seed-to-seed spread of training as well as
    the finite evaluation set; an episode-only bootstrap of seed-averaged outcomes is several times
    narrower than the spread between seeds, and would call noise a difference.
    """
    seeds = np.random.default_rng(stream).integers(0, m.shape[0], size=(idx.shape[0], m.shape[0]))
    return np.take_along_axis(m[seeds].mean(1), idx, axis=1)


@dataclass
class Cell:
    """One metric of one row: mean and std over seeds, bootstrap interval over seeds and episodes."""

    mean: float
    std: float
    lo: float
    hi: float
    n_seeds: int

    def text(self) -> str:
        """`mean ± std [lo, hi]` in percent."""
        return f"{100 * self.mean:.1f} ± {100 * self.std:.1f} [{100 * self.lo:.1f}, {100 * self.hi:.1f}]"


def cells_of(runs: list[Run], split: str, keys: list, idx: np.ndarray) -> dict[str, Cell]:
    s, c, t = _episode_matrix(runs, split, keys)
    sr_seed, gc_seed = s.mean(1), c.sum(1) / np.maximum(t.sum(1), 1)
    tot = np.maximum(t[0][idx].sum(1), 1)  # every run has the same episodes, hence the same totals
    sr_boot = _resampled(s, idx, 1).mean(1)
    gc_boot = _resampled(c, idx, 1).sum(1) / tot
    out = {}
    for name, per_seed, boot in (("SR", sr_seed, sr_boot), ("GC", gc_seed, gc_boot)):
        lo, hi = np.percentile(boot, [2.5, 97.5])
        out[name] = Cell(float(per_seed.mean()), float(per_seed.std(ddof=1)) if len(per_seed) > 1 else 0.0,
                         float(lo), float(hi), len(per_seed))
    return out


def paired_delta(runs: list[Run], base: list[Run], split: str, keys: list,
                  idx: np.ndarray) -> dict[str, tuple[float, float, float, float]]:
    """Row − baseline on the same episodes, for SR and (pooled) GC: Δ, 95% interval, two-sided p.

    Episodes are always paired (both sides take the same draw). Seeds are paired too when both sides
    ran the same seeds: a seed fixes the initial weights and the order of the training data, which
    the perturbation leaves alone, and at small scale that shared part is most of the seed-to-seed
    spread. With different seed sets each side's seeds are resampled independently.
    """
    paired = sorted(r.seed for r in runs) == sorted(r.seed for r in base)
    runs, base = sorted(runs, key=lambda r: r.seed), sorted(base, key=lambda r: r.seed)
    s, c, t = _episode_matrix(runs, split, keys)
    bs, bc, _ = _episode_matrix(base, split, keys)
    tot = t[0]
    boot_tot = np.maximum(tot[idx].sum(1), 1)
    out = {}
    for name, row, ref in (("SR", s, bs), ("GC", c, bc)):
        diff = _resampled(row, idx, 1).sum(1) - _resampled(ref, idx, 1 if paired else 2).sum(1)
        if name == "SR":
            point, boot = float((row.mean(0) - ref.mean(0)).mean()), diff / idx.shape[1]
        else:
            point, boot = float((row.mean(0).sum() - ref.mean(0).sum()) / max(tot.sum(), 1)), diff / boot_tot
        lo, hi = np.percentile(boot, [2.5, 97.5])
        p = min(1.0, 2 * min((boot <= 0).mean(), (boot >= 0).mean()))
        out[name] = (point, float(lo), float(hi), float(p))
    return out


@dataclass(frozen=True)
class Detectable:
    """The smallest difference to the baseline that this design (its seeds and episodes) would find
    with probability POWER at p < LEVEL, from the variance the runs themselves show."""

    se: float  # standard error of Δ
    mdd: float  # (z_{1-LEVEL/2} + z_{POWER}) × se
    seeds_measured: bool  # False with one seed per side: the seed-to-seed part is unmeasured, mdd a lower bound

    @property
    def sized(self) -> bool:
        """False when nothing varied (e.g. both sides at SR 0 on every episode): no difference can be
        sized, and an MDD of zero would claim a perfect design."""
        return self.se != 0.0

    def text(self) -> str:
        """`x.x` in points, `≥` when the seed variance could not be measured, `n/a` when not `sized`."""
        if not self.sized:
            return "n/a"
        return ("" if self.seeds_measured else "≥ ") + f"{100 * self.mdd:.1f}"


def _seed_variance(y: np.ndarray) -> float:
    """σ²_seed of a (seeds × episodes) table under y_se = μ + a_s + b_e + ε_se, from the two-way
    ANOVA mean squares ((MS_seed − MS_residual) / n_episodes, at least 0); 0 with one seed."""
    n_s, n_e = y.shape
    if n_s < 2 or n_e < 2:
        return 0.0
    row, col, grand = y.mean(1, keepdims=True), y.mean(0, keepdims=True), y.mean()
    ms_seed = n_e * float(((row - grand) ** 2).sum()) / (n_s - 1)
    ms_res = float(((y - row - col + grand) ** 2).sum()) / ((n_s - 1) * (n_e - 1))
    return max(0.0, (ms_seed - ms_res) / n_e)


def detectable_difference(row: np.ndarray, base: np.ndarray, paired: bool) -> Detectable:
    """Standard error and minimum detectable difference of mean(row) − mean(base), both
    (seeds × episodes) on the same episodes.

    Var(Δ) = seed part + Var_e(d̄_e) / n_e, where d̄_e is episode e's seed-averaged difference (its
    variance holds the episode effect and the seed × episode noise) and the seed part is
    σ²_seed(row − base) / n_s for seed-paired runs, σ²_seed(row) / n_row + σ²_seed(base) / n_base
    otherwise. For paired runs this is the two-way random-effects variance of a grand mean,
    (MS_seed + MS_episode − MS_residual) / (n_s n_e). An analytic counterpart of the bootstrap
    interval, sharing none of its code.
    """
    n_e = row.shape[1]
    d_e = row.mean(0) - base.mean(0)
    episode_part = float(d_e.var(ddof=1)) / n_e if n_e > 1 else 0.0
    if paired:
        seed_part = _seed_variance(row - base) / row.shape[0]
    else:
        seed_part = _seed_variance(row) / row.shape[0] + _seed_variance(base) / base.shape[0]
    se = float(np.sqrt(episode_part + seed_part))
    z = NormalDist().inv_cdf(1 - LEVEL / 2) + NormalDist().inv_cdf(POWER)
    return Detectable(se, z * se, min(row.shape[0], base.shape[0]) > 1)


def _detectable(runs: list[Run], base: list[Run], split: str, keys: list) -> dict[str, Detectable]:
    """SR's and GC's detectable differences; GC as episodes' completed conditions over the mean
    total, so that its mean over episodes is the pooled GC and the same formula applies."""
    paired = sorted(r.seed for r in runs) == sorted(r.seed for r in base)
    runs, base = sorted(runs, key=lambda r: r.seed), sorted(base, key=lambda r: r.seed)
    s, c, t = _episode_matrix(runs, split, keys)
    bs, bc, _ = _episode_matrix(base, split, keys)
    mean_total = max(float(t[0].mean()), 1e-12)
    return {"SR": detectable_difference(s, bs, paired),
            "GC": detectable_difference(c / mean_total, bc / mean_total, paired)}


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
    baseline: str = ""  # the label of the row every Δ and MDD is against ("" when there is none)


def row_stats(cond: Condition, runs: list[Run], base: list[Run] | None, splits: list[str], keys: dict,
              idx: dict) -> Row:
    """One row's statistics: its runs (the seeds of one condition) on the common episodes `keys`."""
    cells, delta, detectable = {}, {}, {}
    for s in splits:
        if s not in idx:
            continue
        cells[s] = cells_of(runs, s, keys[s], idx[s])
        if base is not None and base is not runs:
            delta[s] = paired_delta(runs, base, s, keys[s], idx[s])
            detectable[s] = _detectable(runs, base, s, keys[s])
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
    return Row(cond, runs, cells, delta, f1, support, sr_type, f1_std, detectable)


def per_type_split(splits) -> str | None:
    """The split of the per-type tables (F1, SR per task type): valid unseen when the runs have it."""
    return "valid_unseen" if "valid_unseen" in splits else next(iter(splits), None)


def row_diagnostics(row: Row) -> dict[str, float]:
    """The row's MAT diagnostics: each run's mean over its last 10% of steps, averaged over its seeds."""
    runs = [r.diagnostics for r in row.runs if r.diagnostics]
    return {k: float(np.mean([d[k] for d in runs])) for k in DIAGNOSTICS} if runs else {}

