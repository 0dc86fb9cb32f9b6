"""The report's bootstrap: per row and split, mean ± std over seeds with a 95% interval, and the paired
difference to the baseline with its interval and p, from replicates that resample training seeds and ALFRED
*trials*.

Those are the units that vary independently. A fold's episodes are about three annotations (repeat_idx) of
each trial, the same scene, objects and plan, so their outcomes are strongly correlated; every interval and
p-value therefore draws whole trials (all their annotations together), never single episodes, and every row
takes the same draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from alfredmat.report.runs import Run

BOOTSTRAP = 2000


def episode_matrix(runs: list[Run], split: str, keys: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(seeds × episodes) success, completed and total arrays on a common episode list (every statistic's input)."""
    s = np.array([[r.splits[split].success[k] for k in keys] for r in runs])
    c = np.array([[r.splits[split].completed[k] for k in keys] for r in runs])
    t = np.array([[r.splits[split].total[k] for k in keys] for r in runs])
    return s, c, t


def trial_index(keys: list) -> np.ndarray:
    """Each episode's trial, as an index into the sorted trial ids: the trial is the first part of the
    episode's key (results.json's `trial`; the second part is its `repeat_idx`)."""
    trials = [k[0] for k in keys]
    names = {t: i for i, t in enumerate(sorted(set(trials)))}
    return np.array([names[t] for t in trials], dtype=np.int64)


@dataclass(frozen=True)
class Draws:
    """The bootstrap's draws on one split's common episodes: BOOTSTRAP replicates, each drawing the
    trials with replacement (a drawn trial brings all of its annotations). Shared by every row of a
    table, so that differences between rows are paired on the same draws."""

    trial_of: np.ndarray  # (episodes,) the trial index of each episode
    weights: np.ndarray  # (BOOTSTRAP, trials): how often each trial is drawn in each replicate

    @property
    def n_trials(self) -> int:
        return self.weights.shape[1]

    def trial_sums(self, m: np.ndarray) -> np.ndarray:
        """(rows × episodes) → (rows × trials): each trial's sum over its episodes."""
        out = np.zeros((m.shape[0], self.n_trials))
        np.add.at(out.T, self.trial_of, m.T)
        return out


def boot_draws(keys: list, seed: int = 0) -> Draws:
    """Trial draws for the episodes `keys` ((trial, repeat_idx) pairs)."""
    trial_of = trial_index(keys)
    n = int(trial_of.max()) + 1 if len(trial_of) else 0
    drawn = np.random.default_rng(seed).integers(0, n, size=(BOOTSTRAP, n))
    weights = np.zeros((BOOTSTRAP, n))
    np.add.at(weights, (np.arange(BOOTSTRAP)[:, None], drawn), 1.0)
    return Draws(trial_of, weights)


def _resampled(m: np.ndarray, draws: Draws, stream: int) -> np.ndarray:
    """(replicates,): each replicate draws the seeds with replacement, averages each trial's sum over
    them, and adds up the replicate's trial draw.

    Resampling both levels makes an interval cover the seed-to-seed spread of training as well as the
    finite set of trials; resampling episodes instead would treat a trial's three annotations as three
    independent tasks and call noise a difference.
    """
    sums = draws.trial_sums(m)
    seeds = np.random.default_rng(stream).integers(0, m.shape[0], size=(draws.weights.shape[0], m.shape[0]))
    return (sums[seeds].mean(1) * draws.weights).sum(1)


def _count(draws: Draws, per_episode: np.ndarray) -> np.ndarray:
    """(replicates,): the sum of a per-episode quantity (1 for counting episodes, totals) over each draw."""
    return draws.weights @ draws.trial_sums(per_episode[None])[0]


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


def cells_of(runs: list[Run], split: str, keys: list, draws: Draws) -> dict[str, Cell]:
    """SR's and (pooled) GC's cells of one row on the common episodes `keys`."""
    s, c, t = episode_matrix(runs, split, keys)
    sr_seed, gc_seed = s.mean(1), c.sum(1) / np.maximum(t.sum(1), 1)
    n = np.maximum(_count(draws, np.ones(len(keys))), 1)
    tot = np.maximum(_count(draws, t[0]), 1)  # every run has the same episodes, hence the same totals
    sr_boot = _resampled(s, draws, 1) / n
    gc_boot = _resampled(c, draws, 1) / tot
    out = {}
    for name, per_seed, boot in (("SR", sr_seed, sr_boot), ("GC", gc_seed, gc_boot)):
        lo, hi = np.percentile(boot, [2.5, 97.5])
        out[name] = Cell(float(per_seed.mean()), float(per_seed.std(ddof=1)) if len(per_seed) > 1 else 0.0,
                         float(lo), float(hi), len(per_seed))
    return out


def seeds_paired(runs: list[Run], base: list[Run]) -> bool:
    """Both sides ran the same seeds, so that the comparisons pair them."""
    return sorted(r.seed for r in runs) == sorted(r.seed for r in base)


def paired_delta(runs: list[Run], base: list[Run], split: str, keys: list,
                 draws: Draws) -> dict[str, tuple[float, float, float, float]]:
    """Row − baseline on the same episodes, for SR and (pooled) GC: Δ, 95% interval, two-sided p.

    Trials are always paired (both sides take the same draw). Seeds are paired too when both sides
    ran the same seeds: a seed fixes the initial weights and the order of the training data, which
    the perturbation leaves alone, and at small scale that shared part is most of the seed-to-seed
    spread. With different seed sets each side's seeds are resampled independently.
    """
    paired = seeds_paired(runs, base)
    runs, base = sorted(runs, key=lambda r: r.seed), sorted(base, key=lambda r: r.seed)
    s, c, t = episode_matrix(runs, split, keys)
    bs, bc, _ = episode_matrix(base, split, keys)
    tot = t[0]
    denominators = {"SR": np.maximum(_count(draws, np.ones(len(keys))), 1), "GC": np.maximum(_count(draws, tot), 1)}
    out = {}
    for name, row, ref in (("SR", s, bs), ("GC", c, bc)):
        boot = (_resampled(row, draws, 1) - _resampled(ref, draws, 1 if paired else 2)) / denominators[name]
        if name == "SR":
            point = float((row.mean(0) - ref.mean(0)).mean())
        else:
            point = float((row.mean(0).sum() - ref.mean(0).sum()) / max(tot.sum(), 1))
        lo, hi = np.percentile(boot, [2.5, 97.5])
        p = min(1.0, 2 * min((boot <= 0).mean(), (boot >= 0).mean()))
        out[name] = (point, float(lo), float(hi), float(p))
    return out


def _fold_replicates(runs: list[Run], split: str, keys: list, draws: Draws, stream: int) -> dict[str, np.ndarray]:
    """(replicates,) SR and pooled GC of one row on one fold, its seeds drawn by `stream`."""
    s, c, t = episode_matrix(runs, split, keys)
    return {"SR": _resampled(s, draws, stream) / np.maximum(_count(draws, np.ones(len(keys))), 1),
            "GC": _resampled(c, draws, stream) / np.maximum(_count(draws, t[0]), 1)}


def _fold_point(runs: list[Run], split: str, keys: list) -> dict[str, float]:
    s, c, t = episode_matrix(runs, split, keys)
    return {"SR": float(s.mean()), "GC": float(c.mean(0).sum() / max(t[0].sum(), 1))}


def fold_gap(runs: list[Run], base: list[Run] | None, keys: dict[str, list], draws: dict[str, Draws],
             folds: tuple[str, str] = ("valid_seen", "valid_unseen")) -> tuple[dict, dict]:
    """The row's first-fold − second-fold SR and GC, (gap, lo, hi), and the same gap minus the baseline's,
    (Δ, lo, hi, two-sided p); the second dict is empty without a baseline.

    One trained model is scored on both folds, so each replicate draws the seeds once for both (the same
    stream) and each fold's trials from its own draws (the folds hold different trials). Against the
    baseline, trials are paired within each fold and seeds as in `paired_delta`.
    """
    first, second = folds
    is_base = base is None or base is runs
    runs = sorted(runs, key=lambda r: r.seed)
    pa, pb = (_fold_point(runs, f, keys[f]) for f in folds)
    point = {m: pa[m] - pb[m] for m in ("SR", "GC")}
    a, b = (_fold_replicates(runs, f, keys[f], draws[f], 1) for f in folds)
    gap = {m: (point[m], *map(float, np.percentile(a[m] - b[m], [2.5, 97.5]))) for m in point}
    if is_base:
        return gap, {}
    stream = 1 if seeds_paired(runs, base) else 2
    base = sorted(base, key=lambda r: r.seed)
    bpa, bpb = (_fold_point(base, f, keys[f]) for f in folds)
    ba, bb = (_fold_replicates(base, f, keys[f], draws[f], stream) for f in folds)
    delta = {}
    for m in point:
        base_point = bpa[m] - bpb[m]
        boot = (a[m] - b[m]) - (ba[m] - bb[m])
        lo, hi = np.percentile(boot, [2.5, 97.5])
        p = min(1.0, 2 * min((boot <= 0).mean(), (boot >= 0).mean()))
        delta[m] = (point[m] - base_point, float(lo), float(hi), float(p))
    return gap, delta
