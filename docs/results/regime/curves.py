"""The regime page's learning curves: both rows' curve.csv side by side, the gaps, and the budget by the rule.

    python docs/results/regime/curves.py --runs runs/regime --out docs/results/regime

Reads RUN/curve/curve.csv of each row (written by `alfredmat curve --run RUN`), copies it to
OUT/curves/<row>.csv (small enough to commit), and writes OUT/curves.md (one table, every checkpoint of
both rows, with the two gaps the page is about) and OUT/curves.png (SR and teacher-forced type accuracy
against epochs). The budget is chosen from HLSM's row alone, by the rule written on the page before any MAT
row was read: the epoch of HLSM's highest valid_unseen SR, the earlier of two equal maxima.
"""

from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path

from alfredmat.evaluate.curve import plot_curves

ROWS = {"HLSM": "hlsm-s0", "MAT (l, g, s) α = 7": "mat-lgs-a7-s0"}
BUDGET_ROW = "HLSM"


def read_curve(path: Path) -> list[dict[str, float]]:
    with path.open() as f:
        return [{k: float(v) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def budget(rows: list[dict[str, float]]) -> dict[str, float]:
    """The checkpoint of the highest valid_unseen SR (the earliest of equal maxima)."""
    best = max(r["valid_unseen_sr"] for r in rows)
    return next(r for r in rows if r["valid_unseen_sr"] == best)


def table(curves: dict[str, list[dict[str, float]]]) -> str:
    head = ("| row | epoch | step | valid_seen SR / GC | valid_unseen SR / GC | seen − unseen SR | "
            "type acc: fit / seen / unseen | fit − unseen type acc | arg acc: fit / unseen |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, rows in curves.items():
        for r in rows:
            pct = lambda k, r=r: f"{100 * r[k]:.1f}"
            fit = r.get("fit_type_acc", float("nan"))
            lines.append(
                f"| {name} | {r['epoch']:.2f} | {int(r['step']):,} | {pct('valid_seen_sr')} / {pct('valid_seen_gc')} | "
                f"{pct('valid_unseen_sr')} / {pct('valid_unseen_gc')} | "
                f"{100 * (r['valid_seen_sr'] - r['valid_unseen_sr']):+.1f} | "
                f"{fit:.3f} / {r['valid_seen_type_acc']:.3f} / {r['valid_unseen_type_acc']:.3f} | "
                f"{fit - r['valid_unseen_type_acc']:+.3f} | "
                f"{r.get('fit_arg_acc', float('nan')):.3f} / {r['valid_unseen_arg_acc']:.3f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, default=Path("runs/regime"))
    ap.add_argument("--out", type=Path, default=Path("docs/results/regime"))
    args = ap.parse_args()
    (args.out / "curves").mkdir(parents=True, exist_ok=True)
    curves = {}
    for name, run in ROWS.items():
        src = args.runs / run / "curve" / "curve.csv"
        if not src.is_file():
            print(f"{src}: no curve yet (alfredmat curve --run {args.runs / run} ...); row left out")
            continue
        shutil.copyfile(src, args.out / "curves" / f"{run}.csv")
        curves[name] = read_curve(src)
    if not curves:
        raise SystemExit("no curve to report")
    (args.out / "curves.md").write_text(table(curves))
    plot_curves(curves, args.out / "curves.png")
    if BUDGET_ROW in curves:
        b = budget(curves[BUDGET_ROW])
        last = curves[BUDGET_ROW][-1]["epoch"]
        print(f"budget by the rule: epoch {b['epoch']:.2f} (step {int(b['step']):,}), HLSM valid_unseen SR "
              f"{100 * b['valid_unseen_sr']:.1f}; HLSM's curve reaches epoch {last:.2f}"
              + ("" if last >= 6 else " (not yet 6: the choice is provisional)"))


if __name__ == "__main__":
    main()
