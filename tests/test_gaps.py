"""The report's generalisation gaps: valid_seen − valid_unseen with trials (all their annotations) and seeds as
the resampled units, Δ gap against the baseline, and the fit − valid accuracy from `alfredmat curve`'s fit.json.
Each figure is checked against a computation of its own here (plain Python), never the report's code."""

from __future__ import annotations

import csv
import io
import json
import random
from pathlib import Path

import numpy as np

from alfredmat.report import build_report, render_markdown, write_report

TRIALS = 80


def write_run(root: Path, name: str, perturb: str, seed: int, outcomes: dict[str, dict[tuple[str, int], int]],
              fit: dict | None = None, tf: dict | None = None) -> Path:
    """A run with its own outcomes per fold ((trial, repeat_idx) → success), optionally a scored fit
    (RUN/curve/<last checkpoint>/fit.json, as `alfredmat curve` writes it) and teacher-forced fold totals."""
    d = root / name
    (d / "config.toml").parent.mkdir(parents=True)
    (d / "config.toml").write_text(f'seed = {seed}\nepochs = 1\n[lm]\nname = "tiny"\n[adversarial]\n'
                                   f'perturb = "{perturb}"\nalpha = 7\n')
    for split, eps in outcomes.items():
        res: dict = {"successes": [], "failures": []}
        for (trial, rep), ok in eps.items():
            res["successes" if ok else "failures"].append(
                {"trial": trial, "repeat_idx": rep, "type": "pick_and_place_simple",
                 "completed_goal_conditions": 2 if ok else 1, "total_goal_conditions": 2})
        if tf:
            res["teacher_forced"] = tf[split]
        (d / "eval" / split).mkdir(parents=True)
        (d / "eval" / split / "results.json").write_text(json.dumps(res))
    if fit is not None:
        (d / "checkpoints").mkdir()
        (d / "checkpoints" / "last").write_text("step_00000010\n")
        (d / "curve" / "step_00000010").mkdir(parents=True)
        (d / "curve" / "step_00000010" / "fit.json").write_text(json.dumps(fit))
    return d


def fold_outcomes(rng: random.Random, p_seen: float, p_unseen: float, annotations: int) -> dict:
    """Each trial's annotations share the trial's outcome (all the variance is between trials)."""
    out = {}
    for split, p, prefix in (("valid_seen", p_seen, "S"), ("valid_unseen", p_unseen, "U")):
        eps = {}
        for t in range(TRIALS):
            ok = int(rng.random() < p)
            for r in range(annotations):
                eps[(f"trial_{prefix}{t:03d}", r)] = ok
        out[split] = eps
    return out


def plain_gap_interval(runs: list[dict], reps: int = 3000, seed: int = 11) -> tuple[float, float]:
    """Percentile interval of seen − unseen SR: draw the seeds (once for both folds), then each fold's
    trials; a drawn trial brings all its annotations."""
    rng = random.Random(seed)
    def trials(eps: dict) -> dict[str, list[int]]:
        by: dict[str, list[int]] = {}
        for (t, _), ok in eps.items():
            by.setdefault(t, []).append(ok)
        return by
    per_run = [{s: trials(r[s]) for s in ("valid_seen", "valid_unseen")} for r in runs]
    names = {s: sorted(per_run[0][s]) for s in ("valid_seen", "valid_unseen")}
    gaps = []
    for _ in range(reps):
        seeds = [rng.randrange(len(runs)) for _ in runs]
        rates = {}
        for s in ("valid_seen", "valid_unseen"):
            drawn = [rng.choice(names[s]) for _ in names[s]]
            succ = sum(sum(per_run[i][s][t]) for i in seeds for t in drawn) / len(seeds)
            rates[s] = succ / sum(len(per_run[0][s][t]) for t in drawn)
        gaps.append(rates["valid_seen"] - rates["valid_unseen"])
    lo, hi = np.percentile(gaps, [2.5, 97.5])
    return float(lo), float(hi)


def test_seen_unseen_gap_resamples_trials_and_seeds(tmp_path: Path) -> None:
    """Point and interval equal a plain bootstrap of trials and seeds; three copies of each trial's outcome
    (its annotations) give the interval of one, not one √3 narrower."""
    rng = random.Random(0)
    base = [fold_outcomes(rng, 0.6, 0.35, 3) for _ in range(3)]
    dirs = [write_run(tmp_path, f"hlsm-{s}", "none", s, o) for s, o in enumerate(base)]
    rep = build_report(dirs)
    gap, lo, hi = rep.gaps.rows[0].folds["SR"]
    by_hand = np.mean([np.mean(list(o["valid_seen"].values())) - np.mean(list(o["valid_unseen"].values()))
                       for o in base])
    assert abs(gap - by_hand) < 1e-12
    plain_lo, plain_hi = plain_gap_interval(base)
    assert abs(lo - plain_lo) < 0.03 and abs(hi - plain_hi) < 0.03
    single = [{s: {(t, 0): ok for (t, r), ok in o[s].items() if r == 0} for s in o} for o in base]
    one = build_report([write_run(tmp_path, f"one-{s}", "none", s, o) for s, o in enumerate(single)])
    _, lo1, hi1 = one.gaps.rows[0].folds["SR"]
    assert abs((hi - lo) - (hi1 - lo1)) < 0.03  # an episode bootstrap would give ≈ (hi1 − lo1) / √3
    assert (hi - lo) > 0.1


def test_a_row_that_narrows_the_gap_has_a_negative_delta(tmp_path: Path) -> None:
    """Δ gap = the row's gap − the baseline's (by hand), and a narrower gap on 80 trials × 3 seeds is outside
    the interval's reach of zero; the table and gaps.csv say so, with the family's size."""
    rng = random.Random(1)
    base = [fold_outcomes(rng, 0.6, 0.3, 2) for _ in range(3)]
    row = [fold_outcomes(rng, 0.6, 0.55, 2) for _ in range(3)]
    dirs = [write_run(tmp_path, f"hlsm-{s}", "none", s, o) for s, o in enumerate(base)]
    dirs += [write_run(tmp_path, f"mat-{s}", "l,g,s", s, o) for s, o in enumerate(row)]
    rep = build_report(dirs)
    hlsm, mat = rep.gaps.rows
    sr = lambda o, s: np.mean(list(o[s].values()))
    by_hand = np.mean([sr(o, "valid_seen") - sr(o, "valid_unseen") for o in row]) - np.mean(
        [sr(o, "valid_seen") - sr(o, "valid_unseen") for o in base])
    d, lo, hi, p = mat.vs_base["SR"]
    assert abs(d - by_hand) < 1e-12 and d < -0.1 and hi < 0 and p < 0.05
    assert not hlsm.vs_base and rep.gaps.family_size == 2
    text = render_markdown(rep)
    assert "## Generalisation gaps" in text and "2 Δ-gap comparisons" in text
    write_report(rep, tmp_path / "out")
    lines = list(csv.DictReader(io.StringIO((tmp_path / "out" / "gaps.csv").read_text())))
    mat_sr = next(r for r in lines if r["method"].startswith("MAT") and r["metric"] == "SR")
    assert abs(float(mat_sr["delta_vs_baseline"]) - by_hand) < 1e-6 and mat_sr["family_size"] == "2"


def test_fit_minus_valid_is_read_from_the_curves_fit(tmp_path: Path) -> None:
    """fit − valid per seed from fit.json and results.json's teacher_forced, mean and t interval by hand
    (t(2, 0.975) = 4.3027); a run without a scored fit is named, not counted as zero."""
    rng = random.Random(2)
    fits = [0.95, 0.96, 0.94]
    unseen = [0.90, 0.93, 0.89]
    dirs = []
    for s in range(3):
        tf = {"valid_seen": {"type_accuracy": 0.92, "argument_accuracy": 0.8},
              "valid_unseen": {"type_accuracy": unseen[s], "argument_accuracy": 0.7}}
        dirs.append(write_run(tmp_path, f"hlsm-{s}", "none", s, fold_outcomes(rng, 0.5, 0.4, 1),
                              fit={"type_accuracy": fits[s], "argument_accuracy": 0.85, "episodes": 10}, tf=tf))
    dirs.append(write_run(tmp_path, "mat-0", "l,g,s", 0, fold_outcomes(rng, 0.5, 0.4, 1)))
    rep = build_report(dirs)
    hlsm, mat = rep.gaps.rows
    diffs = np.array(fits) - np.array(unseen)
    mean, lo, hi, n = hlsm.fit["type vs valid_unseen"]
    half = 4.302652729911275 * diffs.std(ddof=1) / np.sqrt(3)
    assert n == 3 and abs(mean - diffs.mean()) < 1e-12 and abs(lo - (mean - half)) < 1e-9 and abs(hi - (mean + half)) < 1e-9
    assert abs(hlsm.fit["argument vs valid_seen"][0] - 0.05) < 1e-12
    assert not mat.fit and "No fit scored for: MAT" in render_markdown(rep)
