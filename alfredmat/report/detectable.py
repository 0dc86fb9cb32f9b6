"""The smallest difference to the baseline that a design (its seeds and trials) would detect: an analytic
counterpart of the bootstrap interval (report/bootstrap.py), sharing none of its code, from the variance the
runs themselves show. docs/evaluation.md, "What the MDD means"."""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from alfredmat.report.bootstrap import episode_matrix, seeds_paired, trial_index
from alfredmat.report.runs import Run
from alfredmat.report.significance import LEVEL

POWER = 0.80  # the detectable difference: two-sided test at p < LEVEL, detected with probability POWER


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


def trial_means(y: np.ndarray, trial_of: np.ndarray | None, w: np.ndarray | None = None) -> np.ndarray:
    """(seeds × episodes) → (seeds × trials) whose mean over trials is each seed's ratio Σ y / Σ w (w: each
    episode's weight in the denominator, 1 for SR; None: every episode its own trial, w = 1).

    A trial enters through its linearised contribution to that ratio, (Y_t − ȳ·W_t)·n_T/N + ȳ (Y_t, W_t
    its sums, ȳ the grand ratio, N = Σ w): the first-order variance of a ratio of sums over drawn trials,
    which is what the bootstrap resamples (trials of 2 to 4 annotations enter by their size)."""
    if trial_of is None:
        return y
    w = np.ones(y.shape[1]) if w is None else w
    n_t = int(trial_of.max()) + 1
    sums = np.zeros((y.shape[0], n_t))
    np.add.at(sums.T, trial_of, y.T)
    weights = np.zeros(n_t)
    np.add.at(weights, trial_of, w)
    total = float(w.sum())
    grand = float(y.sum()) / (y.shape[0] * total)
    return (sums - grand * weights) * n_t / total + grand


def detectable_difference(row: np.ndarray, base: np.ndarray, paired: bool,
                          trial_of: np.ndarray | None = None, w: np.ndarray | None = None) -> Detectable:
    """Standard error and minimum detectable difference of mean(row) − mean(base), both
    (seeds × episodes) on the same episodes, episode e belonging to trial `trial_of[e]` (with weight
    w_e in the denominator of the mean: `trial_means`).

    The episodes are first summed within their trial (`trial_means`), since a trial's annotations
    share scene, objects and plan; then, over the seeds × trials table, Var(Δ) = seed part +
    Var_t(d̄_t) / n_t, where d̄_t is trial t's seed-averaged difference (its variance holds the trial
    effect and the seed × trial noise) and the seed part is σ²_seed(row − base) / n_s for seed-paired
    runs, σ²_seed(row) / n_row + σ²_seed(base) / n_base otherwise. For paired runs this is the two-way
    random-effects variance of a grand mean, (MS_seed + MS_trial − MS_residual) / (n_s n_t). An
    analytic counterpart of the bootstrap interval, sharing none of its code.
    """
    row, base = trial_means(row, trial_of, w), trial_means(base, trial_of, w)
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


def detectables(runs: list[Run], base: list[Run], split: str, keys: list) -> dict[str, Detectable]:
    """SR's and GC's detectable differences; GC as episodes' completed conditions over the mean
    total, so that its mean over episodes is the pooled GC and the same formula applies (each episode
    weighted by its total over the mean in the trials' ratio)."""
    paired = seeds_paired(runs, base)
    runs, base = sorted(runs, key=lambda r: r.seed), sorted(base, key=lambda r: r.seed)
    s, c, t = episode_matrix(runs, split, keys)
    bs, bc, _ = episode_matrix(base, split, keys)
    mean_total = max(float(t[0].mean()), 1e-12)
    trial_of = trial_index(keys)
    return {"SR": detectable_difference(s, bs, paired, trial_of),
            "GC": detectable_difference(c / mean_total, bc / mean_total, paired, trial_of, t[0] / mean_total)}
