"""The report's closed-loop column (ALFRED's subgoal evaluation beside Table 4's F1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from test_report import make_run

from alfredmat.evaluate.subgoals import RESULTS_FILE, SUBDIR, subgoal_results
from alfredmat.report import build_report
from alfredmat.report.render import render_markdown
from alfredmat.report.subgoals import SubgoalOutcome, closed_loop_cells


def _add_subgoals(run: Path, outcomes: dict[str, list[bool]], per_trial: int = 3) -> None:
    """eval/<split>/subgoals/subgoal_results.json written by the job's own function from records."""
    recs = []
    for t, oks in outcomes.items():
        for i, ok in enumerate(oks):
            recs.append({"task": f"x/trial_{i // per_trial:03d}", "trial": f"trial_{i // per_trial:03d}", "type": "t",
                         "repeat_idx": 0, "subgoals": [{"subgoal_idx": i, "subgoal_type": t, "success": ok,
                                                        "path_len": 4, "expert_len": 2, "end_reason": "",
                                                        "held_at_handover": False, "subgoal_instr": ""}]})
    for split in ("valid_seen", "valid_unseen"):
        d = run / "eval" / split / SUBDIR
        d.mkdir(parents=True)
        (d / RESULTS_FILE).write_text(json.dumps(subgoal_results(recs, ("PickupObject", "GotoLocation"), {})))


def test_closed_loop_column_beside_f1(tmp_path: Path) -> None:
    runs = []
    for seed in range(2):
        runs.append(make_run(tmp_path, f"base-{seed}", "none", 0, seed, [1, 0, 1, 0]))
        runs.append(make_run(tmp_path, f"mat-{seed}", "l,g,s", 7, seed, [1, 1, 1, 0]))
    assert "closed loop" not in render_markdown(build_report(runs))  # no subgoal results yet: no column
    for r in runs:  # seed 0 achieves all 12 pickups, seed 1 half
        _add_subgoals(r, {"PickupObject": [True] * 6 + [r.name.endswith("-0")] * 6, "GotoLocation": [False] * 6})
    md = render_markdown(build_report(runs))
    assert "### Table 4 analog, closed loop" in md
    line = next(s for s in md.splitlines() if s.startswith("| HLSM") and "| PickupObject |" in s)
    # base-0 achieves 12/12, base-1 6/12: mean 75 ± 35.4 (std over the two seeds); F1 = mean of 0.5, 0.6
    assert "| 0.550 | 75.0 ± 35.4 [" in line and line.endswith("| 12 |")
    # SR-PLW: each success weighs min(1, 2/4) · 2 of 2 per subgoal → half the SR
    assert "| 37.5 ± 17.7 [" in line
    goto = next(s for s in md.splitlines() if s.startswith("| HLSM") and "| GotoLocation |" in s)
    assert "| — | 0.0 ± 0.0 [0.0, 0.0]" in goto  # no F1 for GotoLocation: no single HLSM type


def test_closed_loop_on_both_folds_with_each_folds_f1_in_csv_and_plot(tmp_path: Path) -> None:
    """Each fold's table reads that fold's F1; closed_loop.csv carries the same numbers, checked against the
    shares counted here; closed_loop.png is drawn."""
    from alfredmat.report import write_report

    runs = [make_run(tmp_path, f"base-{seed}", "none", 0, seed, [1, 0, 1, 0]) for seed in range(2)]
    for r in runs:
        seen = r / "eval" / "valid_seen" / "results.json"
        res = json.loads(seen.read_text())
        res["per_subgoal_f1"] = {"PickupObject": 0.9}  # the seen fold's F1 differs from the unseen one's
        seen.write_text(json.dumps(res))
        _add_subgoals(r, {"PickupObject": [True, True, False] * 2 + [r.name.endswith("-0")] * 3})
    rep = build_report(runs)
    md = render_markdown(rep)
    for fold, f1 in (("valid unseen", "0.550"), ("valid seen", "0.900")):
        head = md.index(f"### Table 4 analog, closed loop: ALFRED's subgoal evaluation ({fold}, %)")
        line = next(s for s in md[head:].splitlines() if s.startswith("| HLSM") and "| PickupObject |" in s)
        assert f"| 2 | PickupObject | {f1} |" in line
    written = write_report(rep, tmp_path / "out", ("csv",))
    assert tmp_path / "out" / "closed_loop.png" in written
    lines = (tmp_path / "out" / "closed_loop.csv").read_text().splitlines()
    rows = {(c[6], c[7]): c for c in (line.split(",") for line in lines[1:])}
    assert set(rows) == {("valid_unseen", "PickupObject"), ("valid_seen", "PickupObject")}
    per_seed = [7 / 9, 4 / 9]  # [T, T, F] x 2 = 4 achieved, plus 3 (seed 0) or 0 (seed 1), of 9
    got = rows[("valid_seen", "PickupObject")]
    assert float(got[8]) == 0.9 and float(rows[("valid_unseen", "PickupObject")][8]) == 0.55
    assert abs(float(got[9]) - np.mean(per_seed)) < 1e-6 and abs(float(got[10]) - np.std(per_seed, ddof=1)) < 1e-6
    assert got[5] == "2" and got[-1] == "9"


def test_trials_are_resampled_together() -> None:
    """Subgoals of one trial move together; resampling trials (not single subgoals) widens the interval.
    The entry-level interval is computed here by hand, independently of the module."""
    keys, outcome = [], {}
    rng = np.random.default_rng(1)
    for trial in range(20):
        ok = bool(rng.random() < 0.5)
        for j in range(6):  # six subgoals per trial, all with the trial's outcome
            keys.append((f"t{trial:02d}", 0, j))
            outcome[keys[-1]] = SubgoalOutcome(float(ok), 2.0 * ok, 2.0)
    sr, _ = closed_loop_cells([outcome], keys)
    s = np.array([outcome[k].success for k in keys])
    idx = np.random.default_rng(0).integers(0, len(s), size=(2000, len(s)))
    lo, hi = np.percentile(s[idx].mean(1), [2.5, 97.5])
    assert sr.lo <= sr.mean <= sr.hi and sr.mean == s.mean()
    assert (sr.hi - sr.lo) > 1.8 * (hi - lo)  # √6 ≈ 2.4 for perfectly clustered outcomes


def test_archive_keeps_the_closed_loop_column(tmp_path: Path) -> None:
    from alfredmat.report import archive_runs

    runs = [make_run(tmp_path, f"base-{seed}", "none", 0, seed, [1, 0, 1, 0]) for seed in range(2)]
    for r in runs:
        _add_subgoals(r, {"PickupObject": [True, False, True] * 2, "GotoLocation": [True] * 3})
    rep = build_report(runs)
    slim = archive_runs(rep, tmp_path / "archive")
    section = [s for s in render_markdown(rep).splitlines() if "closed loop" in s or "| PickupObject |" in s]
    assert section and section == [s for s in render_markdown(build_report(slim)).splitlines()
                                   if "closed loop" in s or "| PickupObject |" in s]
