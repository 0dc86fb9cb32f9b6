"""The robustness section as text: report.md's tables of SR / GC under perception noise (and, through
report/language.py, under language profiles) and robustness.csv in long form."""

from __future__ import annotations

import csv
import io

from alfredmat.report.robustness import Robustness
from alfredmat.report.runs import SPLIT_NAMES
from alfredmat.report.significance import SeedTest, disagree, fmt_interval, fmt_p, holm_text

# How the profile tables of the robustness and language sections read (the same statistics in both).
DELTA_LEGEND = ("mean ± std over seeds [95% bootstrap interval, seeds and trials]; Δ = difference to HLSM under the "
                "same profile on the same episodes (trials paired, seeds paired where both sides ran the same seeds) "
                "[95% interval] (bootstrap p, Holm-adjusted over the fold's table, ✓ below 0.05 after it; seeds p = "
                "the seed-level t-test, `disagree` when one is below 0.05 and the other not). Each fold's Δ table is "
                "one family, each fold's Δ-loss table another; all of them exploratory.\n\n")


def render_robustness_markdown(rob: Robustness) -> str:
    """The robustness section of report.md."""
    out = io.StringIO()
    out.write("\n## Robustness: SR and GC under perception noise, %\n\n")
    out.write("`alfredmat eval --perception P` (docs/evaluation.md, \"Perception noise\"): the controller acts on "
              "the map of a noisy perception model, the world judges the true state. " + DELTA_LEGEND)
    out.write("| profile | objects in view missed | detections mislabelled | false detections / episode | "
              "mean depth shift (m) |\n|---|---|---|---|---|\n")
    for prof in rob.profiles:
        n = rob.noise.get(prof, {})
        cells = [f"{100 * n['missed_fraction']:.1f} %" if "missed_fraction" in n else ("0" if prof == "oracle" else "—"),
                 f"{100 * n['confused_fraction']:.1f} %" if "confused_fraction" in n else ("0" if prof == "oracle" else "—"),
                 f"{n['spurious_per_episode']:.2f}" if "spurious_per_episode" in n else ("0" if prof == "oracle" else "—"),
                 f"{n['depth_shift_m_mean']:.3f}" if "depth_shift_m_mean" in n else ("0" if prof == "oracle" else "—")]
        out.write(f"| {prof} | " + " | ".join(cells) + " |\n")
    for split in rob.splits:
        out.write(profile_delta_markdown(rob, split))
        out.write(loss_markdown(rob, split, "What the noise cost", "oracle", (
            ", and Δ loss = the row's loss − HLSM's loss at the same profile [95% interval] (p): **negative = the "
            "row degrades less than HLSM**")))
    return out.getvalue()


def fmt_delta(d: tuple[float, float, float, float], adj: tuple[float, float | None] | None = None,
               test: SeedTest | None = None) -> str:
    """`Δ [lo, hi] (p=…, Holm …; seeds p=…)`, ✓ where the Holm-adjusted p stays below LEVEL."""
    holm = f", Holm {holm_text(adj[0])}" if adj else ""
    seeds = f"; seeds p={fmt_p(test.p)}{' (disagree)' if disagree(d[3], test) else ''}" if test is not None else ""
    return f"{fmt_interval(d)} (p={fmt_p(d[3])}{holm}{seeds})"


def profile_delta_markdown(rob: Robustness, split: str) -> str:
    """One fold's table of SR / GC per row and profile with Δ to HLSM under the same profile, and its counts."""
    out = io.StringIO()
    out.write(f"\n### {SPLIT_NAMES[split]}\n\n| method | profile | seeds | SR | GC | Δ SR | Δ GC |\n"
              "|---|---|---|---|---|---|---|\n")
    for i, row in enumerate(rob.rows):
        for prof in rob.profiles:
            k = (split, prof, i)
            c = rob.cells.get(k)
            if c is None:
                continue
            d = rob.delta.get(k, {})
            ds = [fmt_delta(d[m], rob.adjusted.get(k, {}).get(m), rob.seed.get(k, {}).get(m)) if m in d else "—"
                  for m in ("SR", "GC")]
            out.write(f"| {row.condition.label} | {prof} | {c['SR'].n_seeds} | {c['SR'].text()} | "
                      f"{c['GC'].text()} | {ds[0]} | {ds[1]} |\n")
    counts = ", ".join(f"{p} {rob.episodes[(split, p)]}" for p in rob.profiles if (split, p) in rob.episodes)
    out.write(f"\nEpisodes per profile: {counts}; family: {rob.family_size(split)} comparisons\n")
    return out.getvalue()


def loss_markdown(rob: Robustness, split: str, title: str, reference: str, reading: str) -> str:
    """What the profile cost each row (reference − profile), and that loss against HLSM's; "" without losses.
    `title` and `reference` word the heading, `reading` the intro's end, for the kind of profile."""
    keys = [(prof, i) for i in range(len(rob.rows)) for prof in rob.profiles if (split, prof, i) in rob.loss]
    if not keys:
        return ""
    out = io.StringIO()
    out.write(f"\n#### {title}, {SPLIT_NAMES[split]}: {reference} − profile, points\n\n"
              f"The row's own loss on the same episodes and seeds (mean ± std over seeds [95% interval]){reading}. "
              f"Family: {rob.family_size(split, loss=True)} comparisons.\n\n"
              "| method | profile | seeds | SR lost | GC lost | Δ SR lost vs HLSM | Δ GC lost vs HLSM |\n"
              "|---|---|---|---|---|---|---|\n")
    for prof, i in keys:
        k = (split, prof, i)
        c, d = rob.loss[k], rob.loss_delta.get(k, {})
        ds = [fmt_delta(d[m], rob.loss_adjusted.get(k, {}).get(m), rob.loss_seed.get(k, {}).get(m)) if m in d
              else "—" for m in ("SR", "GC")]
        out.write(f"| {rob.rows[i].condition.label} | {prof} | {c['SR'].n_seeds} | {c['SR'].text()} | "
                  f"{c['GC'].text()} | {ds[0]} | {ds[1]} |\n")
    return out.getvalue()


def render_robustness_csv(rob: Robustness) -> str:
    """robustness.csv: one line per (row, split, profile, metric); *_holm over the fold's Δ (or Δ-loss) table."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "perturb", "optimizer", "alpha", "split", "profile", "metric", "seeds", "mean", "std",
                "ci_lo", "ci_hi", "delta", "delta_lo", "delta_hi", "delta_p",
                "delta_p_holm", "seed_p", "seed_p_holm", "loss_delta_p_holm", "loss_seed_p", "loss_seed_p_holm", "impl",
                "loss", "loss_lo", "loss_hi", "loss_delta", "loss_delta_lo", "loss_delta_hi", "loss_delta_p"])
    for (split, prof, i), cells in rob.cells.items():
        c = rob.rows[i].condition
        for m, cell in cells.items():
            d = rob.delta.get((split, prof, i), {}).get(m)
            loss = rob.loss.get((split, prof, i), {}).get(m)
            ld = rob.loss_delta.get((split, prof, i), {}).get(m)
            k = (split, prof, i)
            w.writerow([c.label, c.perturb, c.optimizer, c.alpha, split, prof, m, cell.n_seeds, f"{cell.mean:.6f}",
                        f"{cell.std:.6f}", f"{cell.lo:.6f}", f"{cell.hi:.6f}",
                        *([f"{x:.6f}" for x in d] if d else [""] * 4),
                        *_adjusted_cols(rob.adjusted.get(k, {}).get(m), rob.seed.get(k, {}).get(m)),
                        *_adjusted_cols(rob.loss_adjusted.get(k, {}).get(m), rob.loss_seed.get(k, {}).get(m)),
                        c.impl,
                        *([f"{x:.6f}" for x in (loss.mean, loss.lo, loss.hi)] if loss else [""] * 3),
                        *([f"{x:.6f}" for x in ld] if ld else [""] * 4)])
    return buf.getvalue()


def _adjusted_cols(adj: tuple[float, float | None] | None, test: SeedTest | None) -> list[str]:
    """Holm p, seed-test p, its Holm p ("" where absent)."""
    return [f"{adj[0]:.6f}" if adj else "", f"{test.p:.6f}" if test else "",
            f"{adj[1]:.6f}" if adj and adj[1] is not None else ""]
