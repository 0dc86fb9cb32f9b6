"""Table 3 as data: report.csv in long form (every figure of every row, split and metric, for a script) and
report.tex (the LaTeX tabular of a paper)."""

from __future__ import annotations

import csv
import io

from alfredmat.condition import Condition
from alfredmat.report.runs import SPLIT_NAMES, SPLITS
from alfredmat.report.significance import disagree
from alfredmat.report.stats import Report


def method_marks(c: Condition) -> tuple[str, str, str, str]:
    """Table 3's MAT, δ_l, δ_g and δ_s columns: ✓ or ""."""
    mat = "✓" if not c.baseline and c.optimizer in ("mat", "reference") else ""
    return (mat,) + tuple("✓" if x in c.perturb.split(",") else "" for x in "lgs")  # type: ignore[return-value]


def render_csv(rep: Report) -> str:
    """Table 3 in long form: one line per (row, split, metric). ci_* and delta_* are the seeds-and-trials
    bootstrap; seed_* the seed-level t-test; *_holm the Holm-adjusted p over the table's family
    (`family_size` comparisons; empty for the primary, `primary` = true); impl: fused | naive | -."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "perturb", "optimizer", "alpha", "step", "impl", "seeds", "split", "metric", "mean", "std",
                "ci_lo", "ci_hi", "delta", "delta_lo", "delta_hi", "delta_p", "delta_p_holm", "seed_test", "seed_t",
                "seed_df", "seed_p", "seed_p_holm", "seed_lo", "seed_hi", "tests_disagree", "primary", "family_size",
                "delta_se", "mdd", "mdd_seeds_measured", "resampled"])
    for r in rep.rows:
        c = r.condition
        for s, metrics in r.cells.items():
            for m, cell in metrics.items():
                d = r.delta.get(s, {}).get(m)
                adj = r.adjusted.get(s, {}).get(m)
                test = r.seed_test.get(s, {}).get(m)
                primary = rep.is_primary(r, s, m)
                delta = [f"{x:.6f}" for x in d] if d else ["", "", "", ""]
                delta.append(f"{adj[0]:.6f}" if adj else "")
                if test is not None:
                    delta += ["paired" if test.paired else "welch", f"{test.t:.6f}", f"{test.df:g}", f"{test.p:.6f}",
                              f"{adj[1]:.6f}" if adj and adj[1] is not None else "", f"{test.lo:.6f}",
                              f"{test.hi:.6f}", str(disagree(d[3], test)).lower()]
                else:
                    delta += [""] * 8
                delta += [str(primary).lower() if d else "", str(rep.family_size) if d and not primary else ""]
                det = r.detectable.get(s, {}).get(m)
                delta += ([f"{det.se:.6f}", f"{det.mdd:.6f}" if det.sized else "", str(det.seeds_measured).lower()]
                          if det else ["", "", ""])
                w.writerow([c.label, c.perturb, c.optimizer, c.alpha, c.step, c.impl, cell.n_seeds, s, m,
                            f"{cell.mean:.6f}", f"{cell.std:.6f}", f"{cell.lo:.6f}", f"{cell.hi:.6f}", *delta,
                            "seeds,trials"])
    return buf.getvalue()


def render_tex(rep: Report) -> str:
    """Table 3 as a LaTeX tabular (booktabs)."""
    splits = [s for s in SPLITS if s in rep.episodes]
    lines = [r"\begin{tabular}{l" + "c" * 4 + "cc" * len(splits) + "}", r"\toprule",
             "Method & MAT & $\\delta_l$ & $\\delta_g$ & $\\delta_s$ & "
             + " & ".join(f"{SPLIT_NAMES[s]} SR & {SPLIT_NAMES[s]} GC" for s in splits) + r" \\", r"\midrule"]
    for r in rep.rows:
        cols = [r.condition.label.replace("δ", "$\\delta$").replace("α", "$\\alpha$"),
                *(x.replace("✓", "\\checkmark") for x in method_marks(r.condition))]
        for s in splits:
            for m in ("SR", "GC"):
                cell = r.cells[s][m]
                txt = f"{100 * cell.mean:.1f} $\\pm$ {100 * cell.std:.1f}"
                cols.append(f"\\textbf{{{txt}}}" if r.condition in rep.best.get((s, m), ()) else txt)
        lines.append(" & ".join(cols) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"
