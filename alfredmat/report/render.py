"""report.md: every table of the report as Markdown (Table 3 with its comparisons and detectable differences,
the settings, MAT's diagnostics, Table 4, SR per task type, the closed-loop subgoal column and the robustness
section). The long-form csv and the tex table are in render_tables.py, the robustness section's text in
render_robustness.py."""

from __future__ import annotations

import io

from alfredmat.alfred.vocab import INTERACTIONS, TASK_TYPES
from alfredmat.condition import IMPL_NAMES, Condition
from alfredmat.report.detectable import POWER
from alfredmat.report.render_gaps import render_gaps_markdown
from alfredmat.report.render_robustness import render_robustness_markdown
from alfredmat.report.render_tables import method_marks
from alfredmat.report.runs import DIAGNOSTICS, SPLIT_NAMES, SPLITS
from alfredmat.report.significance import LEVEL, SeedTest, disagree, fmt_interval, fmt_p, holm_text
from alfredmat.report.stats import Report, Row, per_type_split, row_diagnostics
from alfredmat.report.subgoals import render_closed_loop

# The paper's Table 4 (MAT, its own fold, not stated): ground-truth samples and F1 per subgoal type; no Stop row.
PAPER_TABLE4 = {"PickupObject": (1348, 0.963), "PutObject": (1202, 0.963), "OpenObject": (831, 0.905),
                "CloseObject": (846, 0.998), "ToggleObjectOn": (361, 0.981), "ToggleObjectOff": (221, 0.998),
                "SliceObject": (110, 0.890)}


def render_markdown(rep: Report, settings: bool = True) -> str:
    """All tables as Markdown; `settings=False` leaves out the list of shared settings (for a terminal)."""
    splits = [s for s in SPLITS if s in rep.episodes]
    out = io.StringIO()
    out.write(_primary_markdown(rep))
    out.write("## Table 3 analog: success rate (SR) and goal-condition rate (GC), %\n\n")
    out.write("mean ± std over seeds [95% bootstrap interval, seeds and trials resampled: a drawn trial brings all its "
              "annotations]; **bold** = best mean in the column; Δ = difference to "
              f"{_baseline_text(rep)} on the same episodes [95% bootstrap interval, trials paired, and seeds paired "
              "where both sides ran the same seeds] (two-sided bootstrap p; Holm = adjusted over the table's "
              f"{_family_text(rep)}, ✓ where it stays below {LEVEL:g}). `passes`: how the α + 1 passes of a step "
              f"run, {IMPL_NAMES['fused']} = the encoders once per step, {IMPL_NAMES['naive']} = the whole model "
              "per pass.\n\n")
    head = ["method", "seeds", "MAT", "δ_l", "δ_g", "δ_s", "passes"]
    for s in splits:
        head += [f"{SPLIT_NAMES[s]} SR", f"{SPLIT_NAMES[s]} GC", f"{SPLIT_NAMES[s]} Δ SR", f"{SPLIT_NAMES[s]} Δ GC"]
    out.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
    for r in rep.rows:
        cols = [r.condition.label, str(len(r.runs)), *method_marks(r.condition), _passes(r.condition)]
        for s in splits:
            for m in ("SR", "GC"):
                txt = r.cells[s][m].text()
                cols.append(f"**{txt}**" if r.condition in rep.best.get((s, m), ()) else txt)
            for m in ("SR", "GC"):
                d = r.delta.get(s, {}).get(m)
                cols.append(f"{fmt_interval(d)} ({_p_text(rep, r, s, m)})" if d else "—")
        out.write("| " + " | ".join(cols) + " |\n")
    out.write("\nEpisodes: " + ", ".join(f"{SPLIT_NAMES[s]} {n}" for s, n in rep.episodes.items())
              + "; trials: " + ", ".join(f"{SPLIT_NAMES[s]} {n}" for s, n in rep.trials.items()) + "\n")
    out.write(_comparisons_markdown(rep))
    out.write(_detectable_markdown(rep))
    if rep.gaps is not None:
        out.write(render_gaps_markdown(rep.gaps))
    if settings:
        out.write(_settings_markdown(rep))
        out.write(_diagnostics_markdown(rep))
    if rep.skipped:
        out.write("\n**Left out**: " + "; ".join(rep.skipped) + "\n")
    out.write(_f1_markdown(rep))
    for split, table in rep.closed_loop.items():
        out.write(render_closed_loop(table, SPLIT_NAMES[split]))
    out.write(_task_type_markdown(rep))
    if rep.robustness is not None:
        out.write(render_robustness_markdown(rep.robustness))
    return out.getvalue()


def _passes(c: Condition) -> str:
    return "—" if c.baseline else c.impl


def _p_text(rep: Report, r: Row, split: str, metric: str) -> str:
    """"p=0.04, Holm 0.80" (✓ when the adjusted p stays below LEVEL), or "p=0.04, primary"."""
    p = r.delta[split][metric][3]
    if rep.is_primary(r, split, metric):
        return f"p={fmt_p(p)}, primary"
    adj = r.adjusted.get(split, {}).get(metric)
    return f"p={fmt_p(p)}, Holm {holm_text(adj[0])}" if adj else f"p={fmt_p(p)}"


def _family_text(rep: Report) -> str:
    primary = "; the primary comparison stays out of it" if rep.primary else ""
    return f"family of {rep.family_size} comparisons (every Δ of the table, rows × folds × SR/GC{primary})"


def _primary_markdown(rep: Report) -> str:
    """The declared primary comparison, unadjusted and first; everything else is exploratory."""
    if rep.primary is None:
        return ("**No primary comparison declared** (`alfredmat report --primary NAME`): every comparison below is "
                "exploratory, and each table's are Holm-adjusted as one family.\n\n")
    cond, split, metric = rep.primary
    r = next(row for row in rep.rows if row.condition == cond)
    d, test = r.delta[split][metric], r.seed_test.get(split, {}).get(metric)
    det = r.detectable.get(split, {}).get(metric)
    out = io.StringIO()
    out.write(f"## Primary comparison: {cond.label} − {rep.baseline or 'the baseline'}, {SPLIT_NAMES[split]} "
              f"{metric}\n\n")
    out.write(f"Δ = {fmt_interval(d)} (points; 95% bootstrap interval over seeds and trials), bootstrap p = {fmt_p(d[3])}, "
              "unadjusted (declared before the other comparisons, with `--primary`)")
    if test is not None:
        out.write(f"; seed-level {'paired ' if test.paired else 'Welch '}t-test on the per-seed differences: "
                  f"{test.text()}, 95% [{100 * test.lo:+.1f}, {100 * test.hi:+.1f}]")
    if det is not None:
        out.write(f"; MDD {det.text()}")
    out.write(".")
    if disagree(d[3], test):
        out.write(f" **The two tests disagree** at p < {LEVEL:g}: the verdict rests on the seed-to-seed spread.")
    out.write("\n\nEvery other comparison of this report is **exploratory**.\n\n")
    return out.getvalue()


def _seed_text(test: SeedTest | None, adj: float | None) -> list[str]:
    if test is None:
        return ["—", "—", "—"]
    holm = f", Holm {holm_text(adj)}" if adj is not None else ""
    return [f"{test.text()}{holm}", f"[{100 * test.lo:+.1f}, {100 * test.hi:+.1f}]", ""]


def _comparisons_markdown(rep: Report) -> str:
    """Each Δ beside the seed-level t-test, with both Holm-adjusted p and whether they agree."""
    items = [(r, s, m) for r in rep.rows for s in SPLITS for m in ("SR", "GC") if m in r.delta.get(s, {})]
    if not items:
        return ""
    out = io.StringIO()
    out.write(f"\n### Against {_baseline_text(rep)}: the bootstrap beside the seed-level test\n\n"
              "Bootstrap: seeds and trials resampled, paired (p two-sided). Seed-level: Student's t on the per-seed "
              "differences (paired when both sides ran the same seeds, Welch's otherwise; df = seeds − 1 when paired), "
              "which takes the evaluation set as fixed, with its 95% t interval. Holm: adjusted over the table's "
              f"{_family_text(rep)}; ✓ = below {LEVEL:g} after it. `disagree`: one test is below {LEVEL:g} and "
              "the other is not.\n\n"
              "| method | fold | metric | Δ [95% bootstrap] | p | Holm p | seed-level t (df), p | seed 95% | agree |\n"
              "|---|---|---|---|---|---|---|---|---|\n")
    disagreements = []
    for r, s, m in items:
        d, test = r.delta[s][m], r.seed_test.get(s, {}).get(m)
        if rep.is_primary(r, s, m):
            holm, adj_seed = "primary (unadjusted)", None
        else:
            adj = r.adjusted.get(s, {}).get(m)
            holm = holm_text(adj[0]) if adj else "—"
            adj_seed = adj[1] if adj else None
        seed_cols = _seed_text(test, adj_seed)
        agree = "—" if test is None else ("**disagree**" if disagree(d[3], test) else "agree")
        if test is not None and disagree(d[3], test):
            disagreements.append(f"{r.condition.label}, {SPLIT_NAMES[s]} {m}")
        out.write(f"| {r.condition.label} | {SPLIT_NAMES[s]} | {m} | {fmt_interval(d)} | {fmt_p(d[3])} | {holm} | "
                  f"{seed_cols[0]} | {seed_cols[1]} | {agree} |\n")
    if disagreements:
        out.write(f"\n**The bootstrap and the seed-level test disagree** (one below {LEVEL:g}, the other not) on: "
                  + "; ".join(disagreements) + ". Such a comparison rests on how the few seeds spread; read it as "
                  "unresolved.\n")
    return out.getvalue()


def _baseline_text(rep: Report) -> str:
    """"the baseline (HLSM (no perturbation))": the row every Δ is against, named."""
    return f"the baseline ({rep.baseline})" if rep.baseline else "the baseline"


def _detectable_markdown(rep: Report) -> str:
    """Per comparison with the baseline: Δ, p, and the smallest difference the design would detect."""
    rows = [r for r in rep.rows if r.detectable]
    if not rows:
        return ""
    splits = [s for s in SPLITS if s in rep.episodes]
    out = io.StringIO()
    out.write(f"\n### Against {_baseline_text(rep)}: what this design can detect\n\nMDD = the smallest true difference "
              f"that these seeds and trials would detect with {POWER:.0%} power at p < {LEVEL:g} (two-sided), "
              "(z₀.₉₇₅ + z₀.₈) × SE, with SE from the runs' own seed-to-seed and trial-to-trial variance "
              "(episodes summed within their trial, then two-way random effects over seeds × trials; seeds paired "
              "where both sides ran the same seeds; docs/evaluation.md, \"What the MDD means\"). `≥` marks a lower "
              "bound: with one seed a side the seed variance is not measured; `n/a`: neither side's outcomes vary "
              "(e.g. SR 0 on every episode), so no difference can be sized. A Δ inside ±MDD with p ≥ 0.05 is "
              "a null this design could not have resolved; it does not show that the effect is absent.\n\n")
    head = ["method", "seeds"] + [f"{SPLIT_NAMES[s]} {m}" for s in splits
                                  for m in ("Δ SR", "MDD SR", "Δ GC", "MDD GC")]
    out.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
    for r in rows:
        cols = [r.condition.label, str(len(r.runs))]
        for s in splits:
            for m in ("SR", "GC"):
                d, det = r.delta.get(s, {}).get(m), r.detectable.get(s, {}).get(m)
                cols.append(f"{100 * d[0]:+.1f} ({_p_text(rep, r, s, m)})" if d else "—")
                cols.append(f"{det.text()}" if det else "—")
        out.write("| " + " | ".join(cols) + " |\n")
    return out.getvalue()


def _settings_markdown(rep: Report) -> str:
    """What every run shares (so a table is never read without its scale), and what else varies."""
    out = io.StringIO()
    if rep.shared:
        out.write("\n<details><summary>Settings of every run (config.toml, and the evaluation's episode subset)"
                  "</summary>\n\n" + ", ".join(f"`{k}={v}`" for k, v in rep.shared.items()) + "\n\n</details>\n")
    if rep.varying:
        out.write("\n**Runs also differ in** (beyond method and seed): " + ", ".join(f"`{k}`" for k in rep.varying)
                  + "; rows may not be comparable.\n")
    return out.getvalue()


def _diagnostics_markdown(rep: Report) -> str:
    """Per row: how much δ perturbed (‖δ_m‖/‖φ_m‖), whether it was adversarial (gain), and the KL."""
    rows = [(r, row_diagnostics(r)) for r in rep.rows]
    if not any(d for _, d in rows):
        return ""
    out = io.StringIO()
    out.write("\n<details><summary>MAT diagnostics (metrics.jsonl: mean over each run's last 10% of steps, then "
              "over seeds)</summary>\n\n| method | δ_l/φ_l | δ_g/φ_g | δ_s/φ_s | adv_gain | kl |\n|---|---|---|---|---|---|\n")
    for r, d in rows:
        cells = [f"{d[k]:.3g}" for k in DIAGNOSTICS] if d else ["—"] * len(DIAGNOSTICS)
        out.write(f"| {r.condition.label} | " + " | ".join(cells) + " |\n")
    out.write("\n</details>\n")
    return out.getvalue()


def _f1_markdown(rep: Report) -> str:
    rows = [r for r in rep.rows if r.f1]
    if not rows:
        return ""
    out = io.StringIO()
    out.write(f"\n## Table 4 analog: teacher-forced subgoal-type F1 ({SPLIT_NAMES[per_type_split(rep.episodes)]}, "
              "mean ± std over seeds)\n\n")
    out.write("| method | " + " | ".join(INTERACTIONS) + " |\n|" + "---|" * (len(INTERACTIONS) + 1) + "\n")
    out.write("| ground-truth count | " + " | ".join(str(rows[0].f1_support.get(t, "")) for t in INTERACTIONS) + " |\n")
    for r in rows:
        out.write(f"| {r.condition.label} | " + " | ".join(_f1_text(r, t) for t in INTERACTIONS) + " |\n")
    paper = [PAPER_TABLE4.get(t) for t in INTERACTIONS]
    out.write("| *paper's Table 4 (MAT, simulator): count* | " + " | ".join(f"*{p[0]}*" if p else "—" for p in paper)
              + " |\n| *paper's Table 4: F1* | " + " | ".join(f"*{p[1]:.3f}*" if p else "—" for p in paper) + " |\n")
    return out.getvalue()


def _f1_text(r: Row, t: str) -> str:
    if t not in r.f1:
        return "—"
    return f"{r.f1[t]:.3f} ± {r.f1_std[t]:.3f}" if len(r.runs) > 1 else f"{r.f1[t]:.3f}"


def _task_type_markdown(rep: Report) -> str:
    types = [t for t in TASK_TYPES if any(t in r.sr_by_type for r in rep.rows)]
    if not types:
        return ""
    out = io.StringIO()
    out.write(f"\n## SR per task type ({SPLIT_NAMES[per_type_split(rep.episodes)]}, %, mean over seeds)\n\n")
    out.write("| method | " + " | ".join(types) + " |\n|" + "---|" * (len(types) + 1) + "\n")
    for r in rep.rows:
        out.write(f"| {r.condition.label} | " + " | ".join(
            f"{100 * r.sr_by_type[t]:.1f}" if t in r.sr_by_type else "—" for t in types) + " |\n")
    return out.getvalue()
