"""The report's tests beside the bootstrap: the seed-level t-test (does the seed-to-seed spread explain Δ?),
Holm's adjustment over a family of comparisons, and how p-values are written."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from alfredmat.report.bootstrap import episode_matrix, seeds_paired
from alfredmat.report.runs import Run

LEVEL = 0.05  # every test's two-sided level (the detectable difference's too)


@dataclass(frozen=True)
class SeedTest:
    """Student's t on the per-seed values of the two sides: the paired test on the per-seed differences
    when both ran the same seeds, Welch's otherwise. It treats the evaluation set as fixed and asks only
    whether the seed-to-seed spread explains Δ, the question three seeds answer with two degrees of
    freedom; beside the bootstrap it shows how much the verdict rests on the seeds."""

    mean: float  # mean per-seed difference (= Δ)
    t: float
    df: float
    p: float  # two-sided
    lo: float  # 95% t interval of the mean difference
    hi: float
    paired: bool

    def text(self) -> str:
        """`t(df) = x.xx, p = 0.xx`."""
        return f"t({self.df:.3g}) = {self.t:+.2f}, p={fmt_p(self.p)}"


def seed_test(row: np.ndarray, base: np.ndarray, paired: bool) -> SeedTest | None:
    """The seed-level test of mean(row) − mean(base) from the per-seed values; None with fewer than
    two seeds on a side."""
    from scipy.stats import t as student  # scipy only for the t distribution's tails and quantiles

    row, base = np.asarray(row, float), np.asarray(base, float)
    if paired:
        d = row - base
        if len(d) < 2:
            return None
        mean, se, df = float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))), float(len(d) - 1)
    else:
        if len(row) < 2 or len(base) < 2:
            return None
        v1, v2 = row.var(ddof=1) / len(row), base.var(ddof=1) / len(base)
        mean, se = float(row.mean() - base.mean()), float(np.sqrt(v1 + v2))
        df = float((v1 + v2) ** 2 / (v1 ** 2 / (len(row) - 1) + v2 ** 2 / (len(base) - 1))) if se > 0 else 1.0
    if se == 0:  # every seed gave the same difference: no spread to test against
        t = 0.0 if mean == 0 else float(np.copysign(np.inf, mean))
        return SeedTest(mean, t, df, 1.0 if mean == 0 else 0.0, mean, mean, paired)
    t = mean / se
    half = float(student.ppf(1 - LEVEL / 2, df)) * se
    return SeedTest(mean, t, df, float(2 * student.sf(abs(t), df)), mean - half, mean + half, paired)


def seed_tests(runs: list[Run], base: list[Run], split: str, keys: list) -> dict[str, SeedTest]:
    """SR's and (per-seed pooled) GC's seed-level tests, row − baseline on the common episodes."""
    paired = seeds_paired(runs, base)
    runs, base = sorted(runs, key=lambda r: r.seed), sorted(base, key=lambda r: r.seed)
    s, c, t = episode_matrix(runs, split, keys)
    bs, bc, bt = episode_matrix(base, split, keys)
    per_seed = {"SR": (s.mean(1), bs.mean(1)),
                "GC": (c.sum(1) / np.maximum(t.sum(1), 1), bc.sum(1) / np.maximum(bt.sum(1), 1))}
    out = {}
    for m, (a, b) in per_seed.items():
        test = seed_test(a, b, paired)
        if test is not None:
            out[m] = test
    return out


def holm(ps: list[float]) -> list[float]:
    """Holm's step-down adjustment of a family's p-values (in their order): the i-th smallest is
    multiplied by m − i + 1, then made non-decreasing, capped at 1. Controls the chance of any false
    rejection in the family at the level, under any dependence between the comparisons."""
    order = sorted(range(len(ps)), key=lambda i: ps[i])
    out, running = [0.0] * len(ps), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
        out[i] = running
    return out


def fmt_p(p: float) -> str:
    """A p-value as text: two decimals, three below 0.01, "<0.001" below what 2,000 replicates resolve."""
    return "<0.001" if p < 0.001 else f"{p:.3f}" if p < 0.01 else f"{p:.2f}"


def fmt_interval(d: tuple[float, float, float, float]) -> str:
    """A difference (Δ, lo, hi, p) as `+x.x [+lo, +hi]`, in points."""
    return f"{100 * d[0]:+.1f} [{100 * d[1]:+.1f}, {100 * d[2]:+.1f}]"


def holm_text(p: float) -> str:
    """An adjusted p with ✓ when it stays below LEVEL (the comparison survives the family's adjustment)."""
    return fmt_p(p) + (" ✓" if p < LEVEL else "")


def disagree(p_boot: float, test: SeedTest | None) -> bool:
    """True when the bootstrap and the seed-level test fall on different sides of LEVEL."""
    return test is not None and (p_boot < LEVEL) != (test.p < LEVEL)



def adjust_family(comparisons: dict, tests: dict) -> dict:
    """Holm over one table's comparisons: key → (bootstrap p, seed-test p or None), both adjusted over
    the family (the seed-test p over the comparisons that have one)."""
    keys = list(comparisons)
    boot = dict(zip(keys, holm([comparisons[k][3] for k in keys])))
    with_test = [k for k in keys if tests.get(k) is not None]
    seed = dict(zip(with_test, holm([tests[k].p for k in with_test])))
    return {k: (boot[k], seed.get(k)) for k in keys}
