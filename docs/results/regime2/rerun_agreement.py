"""How far a rerun of a cell is from its first run: the figures of this page's "sitting 23" table.

    python docs/results/regime2/rerun_agreement.py

For each HLSM seed, from the slim copies (docs/results/regime2/cells/hlsm-sS, the first run, and rerun/hlsm-sS):
SR per fold, the share of episodes whose success is the same in both runs (episodes matched by trial and
annotation), the mean loss of the first 50-step bin of curve.json and the median of its bins' seconds a step;
and, as the yardstick, the same agreement between two different seeds of the first runs.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

HERE = Path(__file__).parent
FOLDS = ("valid_seen", "valid_unseen")


def outcomes(cell: Path, fold: str) -> dict[tuple[str, int], bool]:
    """(trial, repeat_idx) -> success, from the cell's results.json of the fold."""
    r = json.loads((cell / "eval" / fold / "results.json").read_text())
    out = {(e["trial"], e["repeat_idx"]): True for e in r["successes"]}
    out.update({(e["trial"], e["repeat_idx"]): False for e in r["failures"]})
    return out


def agreement(a: Path, b: Path, fold: str) -> float:
    """Share of the fold's episodes with the same success in both cells."""
    x, y = outcomes(a, fold), outcomes(b, fold)
    assert x.keys() == y.keys(), (a, b, fold)
    return sum(x[k] == y[k] for k in x) / len(x)


def curve_figures(cell: Path) -> tuple[float, float]:
    """The first 50-step bin's mean loss and the median of the bins' seconds a step."""
    points = json.loads((cell / "curve.json").read_text())["points"]
    return points[0]["loss"], statistics.median(p["seconds"] for p in points)


def main() -> None:
    for seed in (0, 1, 2):
        first, rerun = HERE / "cells" / f"hlsm-s{seed}", HERE / "rerun" / f"hlsm-s{seed}"
        sr = {f: [100 * sum(outcomes(c, f).values()) / len(outcomes(c, f)) for c in (first, rerun)] for f in FOLDS}
        (l0, s0), (l1, s1) = curve_figures(first), curve_figures(rerun)
        print(f"seed {seed}: SR seen {sr['valid_seen'][0]:.1f} -> {sr['valid_seen'][1]:.1f}, unseen "
              f"{sr['valid_unseen'][0]:.1f} -> {sr['valid_unseen'][1]:.1f}; same outcome seen "
              f"{100 * agreement(first, rerun, 'valid_seen'):.1f} %, unseen {100 * agreement(first, rerun, 'valid_unseen'):.1f} %; "
              f"first-bin loss {l0:.6f} -> {l1:.6f}; median s/step {s0:.3f} -> {s1:.3f}")
    for a, b in ((0, 1), (1, 2)):
        ca, cb = HERE / "cells" / f"hlsm-s{a}", HERE / "cells" / f"hlsm-s{b}"
        print(f"first runs, seeds {a} and {b}: same outcome seen {100 * agreement(ca, cb, 'valid_seen'):.1f} %, "
              f"unseen {100 * agreement(ca, cb, 'valid_unseen'):.1f} %")


if __name__ == "__main__":
    main()
