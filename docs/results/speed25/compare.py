"""Issue 25's "same results" check: the 2,000-step HLSM and MAT (l, g, s) α = 7 cells trained with the faster
LingUNet (commit 3efe291, 3 seeds) against the Table 3 cells of the code before it (3 seeds).

Reads only committed files: the slim cells (results.json, diagnostics.json, curve.json) and the 500-step
curves of 3006d3a (old-curves/*.json), so anyone can rerun it:

    python docs/results/speed25/compare.py

Writes compare.md (the table) and curves.png (training loss and teacher-forced type accuracy per 50 steps,
every seed of both codes). Plain Python and numpy, no alfredmat import: an independent reading of the files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
RESULTS = HERE.parent
ROWS = {"hlsm": "HLSM", "mat-lgs-a7": "MAT (l, g, s) α = 7"}
SEEDS = (0, 1, 2)
CODES = {"before (Table 3 cells)": RESULTS / "cells", "3efe291 (this page)": HERE / "cells"}
SPLITS = ("valid_seen", "valid_unseen")


def figures(cell: Path) -> dict[str, float]:
    """SR, GC and teacher-forced type / argument accuracy on both folds, and MAT's diagnostics."""
    out = {}
    for split in SPLITS:
        data = json.loads((cell / "eval" / split / "results.json").read_text())
        overall, tf = data["results"]["all"], data.get("teacher_forced", {})
        tag = "unseen" if split == "valid_unseen" else "seen"
        out[f"SR {tag}"] = 100 * overall["success"]["success_rate"]
        out[f"GC {tag}"] = 100 * overall["goal_condition_success"]["goal_condition_success_rate"]
        out[f"type acc {tag}"] = tf.get("type_accuracy", float("nan"))
        out[f"arg acc {tag}"] = tf.get("argument_accuracy", float("nan"))
    diag = cell / "diagnostics.json"
    if diag.is_file() and not cell.name.startswith("hlsm"):  # HLSM's diagnostics are zero by construction
        d = json.loads(diag.read_text())
        out.update({"KL": d.get("kl", 0.0), "adv gain": d.get("adv_gain", 0.0), "δ/φ l": d.get("delta_ratio_l", 0.0)})
    return out


def welch(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Difference of means b − a and its Welch standard error (seed level)."""
    return float(b.mean() - a.mean()), float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))


def table() -> str:
    lines = ["| row | figure | before: seeds (mean) | 3efe291: seeds (mean) | Δ ± SE (Welch, seeds) | inside the before-range? |",
             "|---|---|---|---|---|---|"]
    for row, label in ROWS.items():
        per_code = {code: [figures(d / f"{row}-s{s}") for s in SEEDS] for code, d in CODES.items()}
        before, after = per_code.values()
        for name in before[0]:
            a = np.array([f[name] for f in before])
            b = np.array([f[name] for f in after])
            d, se = welch(a, b)
            fmt = (lambda x: f"{x:.1f}") if name.startswith(("SR", "GC")) else (lambda x: f"{x:.3f}")
            slack = 0.05 if name.startswith(("SR", "GC")) else 5e-4  # half the last printed digit
            inside = "yes" if a.min() - slack <= b.mean() <= a.max() + slack else "no"
            lines.append(f"| {label} | {name} | {' / '.join(fmt(x) for x in a)} ({fmt(a.mean())}) | "
                         f"{' / '.join(fmt(x) for x in b)} ({fmt(b.mean())}) | {fmt(d)} ± {fmt(se)} | {inside} |")
    return "\n".join(lines)


def curve_points(path: Path, field: str, last_step: int) -> tuple[list[int], list[float]]:
    points = [p for p in json.loads(path.read_text())["points"] if p["step"] <= last_step and field in p]
    return [p["step"] for p in points], [p[field] for p in points]


def plot(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), dpi=120)
    for col, row in enumerate(ROWS):
        for r, (field, ylabel) in enumerate((("clean", "clean task loss"), ("type_acc", "train type accuracy"))):
            ax = axes[r][col]
            for s in SEEDS:
                xs, ys = curve_points(HERE / "old-curves" / f"{row}-s{s}.json", field, 500)
                ax.plot(xs, ys, color="tab:grey", lw=1, label="3006d3a (before)" if s == 0 else None)
                xs, ys = curve_points(HERE / "cells" / f"{row}-s{s}" / "curve.json", field, 2000)
                ax.plot(xs, ys, color="tab:blue", lw=1, label="3efe291" if s == 0 else None)
            ax.set(title=f"{ROWS[row]}", xlabel="step", ylabel=ylabel)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def curve_overlap() -> str:
    """Per row: the 50-step mean clean loss at steps 100-500, the new code's seed mean against the old
    code's seed range, bin by bin."""
    lines = []
    for row, label in ROWS.items():
        old = np.array([curve_points(HERE / "old-curves" / f"{row}-s{s}.json", "clean", 500)[1] for s in SEEDS])
        new = np.array([curve_points(HERE / "cells" / f"{row}-s{s}" / "curve.json", "clean", 500)[1] for s in SEEDS])
        k = min(old.shape[1], new.shape[1])
        old, new = old[:, 1:k], new[:, 1:k]  # the first bin is the initial drop
        inside = ((new.mean(0) >= old.min(0)) & (new.mean(0) <= old.max(0))).sum()
        lines.append(f"- {label}: in {inside} of {old.shape[1]} 50-step bins (steps 51–{50 * k}) the new code's seed-mean "
                     f"clean loss lies inside the old code's seed range; mean |Δ| {np.abs(new.mean(0) - old.mean(0)).mean():.3f} "
                     f"against a mean old seed range of {(old.max(0) - old.min(0)).mean():.3f}.")
    return "\n".join(lines)


def main() -> None:
    text = f"{table()}\n\nTraining curves, first 500 steps:\n\n{curve_overlap()}\n"
    (HERE / "compare.md").write_text(text)
    plot(HERE / "curves.png")
    print(text)


if __name__ == "__main__":
    main()
