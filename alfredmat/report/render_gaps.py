"""The generalisation-gaps section of report.md and gaps.csv (report/gaps.py computes them)."""

from __future__ import annotations

import csv
import io

from alfredmat.report.gaps import FIT_MEASURES, FOLDS, Gaps
from alfredmat.report.significance import LEVEL, fmt_interval, fmt_p, holm_text


def _gap_text(g: tuple[float, float, float]) -> str:
    return f"{100 * g[0]:+.1f} [{100 * g[1]:+.1f}, {100 * g[2]:+.1f}]"


def render_gaps_markdown(gaps: Gaps) -> str:
    """Two tables: seen − unseen SR / GC per row with Δ against the baseline, and fit − valid accuracy."""
    out = io.StringIO()
    out.write("\n## Generalisation gaps\n\n")
    out.write("valid_seen − valid_unseen of the same models, in points [95% bootstrap interval: seeds drawn once "
              "for both folds, each fold's trials drawn on their own]")
    if gaps.family_size:
        out.write(f"; Δ gap = the row's gap − the gap of {gaps.baseline or 'the baseline'} [95% interval, trials "
                  "paired in each fold, seeds paired where both ran the same] (two-sided bootstrap p; Holm over the "
                  f"table's {gaps.family_size} Δ-gap comparisons, ✓ below {LEVEL:g}). A negative Δ gap: the row "
                  "narrows it")
    out.write(".\n\n")
    out.write("| method | seeds | seen − unseen SR | seen − unseen GC | Δ gap SR | Δ gap GC |\n|---|---|---|---|---|---|\n")
    for r in gaps.rows:
        cols = [r.label, str(len(r.seeds)), _gap_text(r.folds["SR"]), _gap_text(r.folds["GC"])]
        for m in ("SR", "GC"):
            d = r.vs_base.get(m)
            cols.append(f"{fmt_interval(d)} (p={fmt_p(d[3])}, Holm {holm_text(r.adjusted[m])})" if d else "—")
        out.write("| " + " | ".join(cols) + " |\n")
    fit_rows = [r for r in gaps.rows if r.fit]
    if fit_rows:
        out.write("\nTeacher-forced accuracy on training annotations (the fit, `alfredmat curve`) minus on each fold: "
                  "mean over the seeds whose fit was scored [95% t interval over those seeds; the fold figures are "
                  "totals, so trials are not resampled here].\n\n")
        head = ["method", "seeds scored"]
        for name in FIT_MEASURES:
            head += [f"{name}: fit / seen / unseen", *(f"{name}: fit − {f.removeprefix('valid_')}" for f in FOLDS)]
        out.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
        for r in fit_rows:
            n = max(v[3] for v in r.fit.values())
            cols = [r.label, str(n)]
            for name in FIT_MEASURES:
                vals = [r.fit_values.get(f"{name} {k}") for k in ("fit", *FOLDS)]
                cols.append(" / ".join("—" if v is None else f"{v:.3f}" for v in vals))
                for f in FOLDS:
                    g = r.fit.get(f"{name} vs {f}")
                    cols.append("—" if g is None else f"{g[0]:+.3f} [{g[1]:+.3f}, {g[2]:+.3f}]" if g[3] > 1
                                else f"{g[0]:+.3f} (one seed: no interval)")
            out.write("| " + " | ".join(cols) + " |\n")
    missing = [r.label for r in gaps.rows if not r.fit]
    if missing:
        out.write(f"\nNo fit scored for: {', '.join(missing)} (`alfredmat curve --run RUN --checkpoints last`).\n")
    return out.getvalue()


def render_gaps_csv(gaps: Gaps) -> str:
    """gaps.csv in long form: one line per (row, gap, metric)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "seeds", "gap", "metric", "value", "lo", "hi", "delta_vs_baseline", "delta_lo", "delta_hi",
                "delta_p", "delta_p_holm", "family_size", "resampled"])
    for r in gaps.rows:
        seeds = ",".join(map(str, r.seeds))
        for m, g in r.folds.items():
            d = r.vs_base.get(m)
            extra = [f"{x:.6f}" for x in d] + [f"{r.adjusted[m]:.6f}", str(gaps.family_size)] if d else [""] * 6
            w.writerow([r.label, seeds, "valid_seen-valid_unseen", m, *(f"{x:.6f}" for x in g), *extra,
                        "seeds,trials"])
        for key, (mean, lo, hi, n) in r.fit.items():
            name, fold = key.split(" vs ")
            bounds = [f"{lo:.6f}", f"{hi:.6f}"] if n > 1 else ["", ""]
            w.writerow([r.label, f"{n} scored", f"fit-{fold}", f"{name}_accuracy", f"{mean:.6f}", *bounds,
                        *[""] * 6, "seeds"])
    return buf.getvalue()
