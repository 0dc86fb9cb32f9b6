"""The report's figures: sr.png (every row), alpha.png (the α sweep, Fig. 4), noise.png (robustness) and
closed_loop.png (ALFRED's subgoal evaluation beside the teacher-forced F1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from alfredmat.report.robustness import Robustness
from alfredmat.report.runs import SPLIT_NAMES, SPLITS
from alfredmat.report.stats import Report


def _save_figure(fig, path: Path) -> None:
    """Every plot's ending: laid out, written without the matplotlib version (byte-stable PNGs), closed."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def plot_alpha(rep: Report, path: Path) -> bool:
    """Fig. 4 analog: SR (and GC beside it) against α for MAT on δ={l,g,s}, one line per split and
    step rule, 95%-interval error bars, the HLSM baseline dashed; False if there is no α sweep."""
    sweep = [r for r in rep.rows if r.condition.perturb == "l,g,s" and r.condition.optimizer == "mat"]
    steps = sorted({r.condition.step for r in sweep})
    if len({r.condition.alpha for r in sweep}) < 2:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120)
    base = next((r for r in rep.rows if r.condition.baseline), None)
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, metric in zip(axes, ("SR", "GC")):
        colours = iter(palette)
        for split, marker, shift in (("valid_unseen", "o", -0.08), ("valid_seen", "s", 0.08)):  # bars side by side
            if split not in rep.episodes:
                continue
            for step in steps:
                rows = sorted((r for r in sweep if r.condition.step == step), key=lambda r: r.condition.alpha)
                colour = next(colours)
                label = SPLIT_NAMES[split] + (f" ({step} step)" if len(steps) > 1 else "")
                cells = [r.cells[split][metric] for r in rows]
                # the 95% interval (seeds and episodes resampled): it has a width with one seed too
                ax.errorbar([r.condition.alpha + shift for r in rows], [100 * c.mean for c in cells],
                            yerr=[[100 * (c.mean - c.lo) for c in cells], [100 * (c.hi - c.mean) for c in cells]],
                            marker=marker, capsize=3, color=colour, label=label)
            if base is not None:
                ax.axhline(100 * base.cells[split][metric].mean, ls="--", lw=1, color=colour,
                           label=f"HLSM, {SPLIT_NAMES[split]}")
        ax.set_xlabel("α (adversarial steps)")
        ax.set_ylabel(f"{metric} (%)")
        alphas = sorted({r.condition.alpha for r in sweep})
        seeds = {a: max(len(r.runs) for r in sweep if r.condition.alpha == a) for a in alphas}
        ax.set_xticks(alphas, [f"{a}\n({seeds[a]} seed{'s' * (seeds[a] > 1)})" for a in alphas]
                      if len(set(seeds.values())) > 1 else [str(a) for a in alphas])
        ax.grid(alpha=0.3)
        ax.set_title(f"{metric} against α (mean over seeds, 95% interval)", fontsize=10)
    axes[0].legend(fontsize=7)
    _save_figure(fig, path)
    return True


def plot_sr(rep: Report, path: Path) -> bool:
    """SR and GC of every row on each split, mean ± std over seeds (bar charts, one panel per
    metric: at small scale SR sits near zero and GC carries the signal); False if there is nothing."""
    splits = [s for s in SPLITS if s in rep.episodes]
    if not rep.rows or not splits:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(rep.rows) + 3), 4.2), dpi=120)
    x = np.arange(len(rep.rows))
    width = 0.8 / len(splits)
    for ax, metric, title in zip(axes, ("SR", "GC"), ("Success rate", "Goal conditions")):
        for k, split in enumerate(splits):
            mean = [100 * r.cells[split][metric].mean for r in rep.rows]
            std = [100 * r.cells[split][metric].std for r in rep.rows]
            ax.bar(x + (k - (len(splits) - 1) / 2) * width, mean, width, yerr=std, capsize=3,
                   label=SPLIT_NAMES[split])
        ax.set_xticks(x)
        ax.set_xticklabels([r.condition.label for r in rep.rows], rotation=25, ha="right", fontsize=7)
        ax.set_ylabel(f"{metric} (%)")
        ax.set_title(f"{title} (mean ± std over seeds)", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    _save_figure(fig, path)
    return True


def plot_noise(rob: Robustness, path: Path, xlabel: str = "perception profile (noise rises to the right)",
               what: str = "perception noise") -> bool:
    """noise.png: SR and GC against the perception profile (oracle → high), one line per row, mean ± std
    over seeds, HLSM dashed; valid unseen (else the first split); False when there is nothing to draw."""
    split = "valid_unseen" if "valid_unseen" in rob.splits else (rob.splits[0] if rob.splits else None)
    if split is None:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120)
    x = np.arange(len(rob.profiles))
    for ax, metric in zip(axes, ("SR", "GC")):
        for i, row in enumerate(rob.rows):
            pts = [(k, rob.cells[(split, p, i)][metric]) for k, p in enumerate(rob.profiles) if (split, p, i) in rob.cells]
            if not pts:
                continue
            base = row.condition.baseline
            ax.errorbar([k for k, _ in pts], [100 * c.mean for _, c in pts], yerr=[100 * c.std for _, c in pts],
                        marker="o", capsize=3, ls="--" if base else "-", color="black" if base else None,
                        label=row.condition.label)
        ax.set_xticks(x)
        ax.set_xticklabels(rob.profiles)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"{metric} (%)")
        ax.grid(alpha=0.3)
        ax.set_title(f"{metric} against {what}, {SPLIT_NAMES[split]} (mean ± std over seeds)", fontsize=9)
    axes[0].legend(fontsize=7)
    _save_figure(fig, path)
    return True


def plot_closed_loop(tables: dict[str, list], path: Path) -> bool:
    """closed_loop.png: per ALFRED subgoal type, each row's closed-loop SR (bars, 95% interval) beside its
    teacher-forced F1 (diamonds) of the HLSM type that names it: named right against achieved; one panel per
    fold's table (report/subgoals.py, `closed_loop_tables`); False when there is none."""
    if not tables:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tables), figsize=(6.5 * len(tables), 5.0), dpi=120, squeeze=False)
    for ax, (split, table) in zip(axes[0], tables.items()):
        types = list(dict.fromkeys(t for _, t, _, _, _ in table))
        labels = list(dict.fromkeys(row.condition.label for row, _, _, _, _ in table))
        width = 0.8 / len(labels)
        for k, label in enumerate(labels):
            entries = [(types.index(t), f1, sr) for row, t, f1, sr, _ in table if row.condition.label == label]
            xs = np.array([i for i, _, _ in entries]) + (k - (len(labels) - 1) / 2) * width
            mean = np.array([100 * sr.mean for _, _, sr in entries])
            err = [mean - [100 * sr.lo for _, _, sr in entries], [100 * sr.hi for _, _, sr in entries] - mean]
            bars = ax.bar(xs, mean, width, yerr=err, capsize=2, label=f"{label}: achieved (closed-loop SR)")
            named = [(x, 100 * f1) for x, (_, f1, _) in zip(xs, entries) if f1 is not None]
            if named:
                ax.plot(*zip(*named), "D", color=bars.patches[0].get_facecolor(), markeredgecolor="black",
                        label=f"{label}: named right (F1 × 100)")
        ax.set_xticks(np.arange(len(types)))
        ax.set_xticklabels(types, rotation=25, ha="right", fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("%")
        ax.grid(axis="y", alpha=0.3)
        ax.set_title(f"Subgoals named right and achieved, {SPLIT_NAMES[split]}", fontsize=10)
    axes[0][0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.28), ncol=2)
    _save_figure(fig, path)
    return True
