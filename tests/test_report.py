"""`alfredmat report`: statistics on hand-made run directories, and purity (copies report the same)."""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from alfredmat.report import ReportError, build_report, read_run, render_csv, render_markdown, write_report

TYPES = ["pick_and_place_simple", "look_at_obj_in_light"]


def make_run(root: Path, name: str, perturb: str, alpha: int, seed: int, successes: list[int],
             optimizer: str = "mat", lm: str = "tiny", literal: bool = True) -> Path:
    """A run directory with config.toml and valid_seen/valid_unseen results in ALFRED's layout."""
    d = root / name
    (d / "eval").mkdir(parents=True)
    alpha = alpha if perturb != "none" else 7  # what train writes for the baseline (its default α; α >= 1 always)
    (d / "config.toml").write_text(
        f'seed = {seed}\nepochs = 1\n[lm]\nname = "{lm}"\n[adversarial]\nperturb = "{perturb}"\nalpha = {alpha}\n'
        f'optimizer = "{optimizer}"\nstep = "{"literal" if literal else "scaled"}"\n[record]\nargv = "train --seed {seed}"\n')  # train's config.toml layout
    for split in ("valid_seen", "valid_unseen"):
        res = {"successes": [], "failures": [], "per_subgoal_f1": {"PickupObject": 0.5 + 0.1 * seed}}
        for i, ok in enumerate(successes):
            ep = {"trial": f"trial_{i:03d}", "repeat_idx": 0, "type": TYPES[i % 2],
                  "completed_goal_conditions": 2 if ok else 1, "total_goal_conditions": 2}
            res["successes" if ok else "failures"].append(ep)
        (d / "eval" / split).mkdir()
        (d / "eval" / split / "f1.json").write_text(json.dumps({"per_type": {"PickupObject": {"f1": 0.5, "support": 10}}}))
        (d / "eval" / split / "results.json").write_text(json.dumps(res))
    return d


@pytest.fixture
def grid(tmp_path):
    rng = np.random.default_rng(0)
    dirs = []
    for seed in range(3):
        dirs.append(make_run(tmp_path, f"base-{seed}", "none", 0, seed, list(rng.random(40) < 0.3)))
        dirs.append(make_run(tmp_path, f"mat3-{seed}", "l,g,s", 3, seed, list(rng.random(40) < 0.5)))
        dirs.append(make_run(tmp_path, f"mat7-{seed}", "l,g,s", 7, seed, list(rng.random(40) < 0.8)))
    return dirs


def test_rows_group_seeds_and_compare_to_baseline(grid):
    rep = build_report(grid)
    assert [r.condition.perturb for r in rep.rows] == ["none", "l,g,s", "l,g,s"]
    assert all(len(r.runs) == 3 for r in rep.rows)
    base, _, mat7 = rep.rows
    cell = mat7.cells["valid_unseen"]["SR"]
    assert cell.lo <= cell.mean <= cell.hi and cell.std > 0
    d, lo, hi, p = mat7.delta["valid_unseen"]["SR"]
    assert d > 0.3 and lo > 0 and p < 0.05
    assert rep.best[("valid_unseen", "SR")] == {mat7.condition}
    assert "valid_unseen" not in base.delta


def test_sr_and_gc_by_hand(tmp_path):
    runs = [make_run(tmp_path, "a", "none", 0, 0, [1, 0, 0, 1]), make_run(tmp_path, "b", "none", 0, 1, [1, 1, 0, 1])]
    rep = build_report(runs)
    cell = rep.rows[0].cells["valid_seen"]
    assert cell["SR"].mean == pytest.approx((0.5 + 0.75) / 2)
    assert cell["SR"].std == pytest.approx(np.std([0.5, 0.75], ddof=1))
    assert cell["GC"].mean == pytest.approx(((6 / 8) + (7 / 8)) / 2)  # pooled over episodes per seed
    assert rep.rows[0].sr_by_type["pick_and_place_simple"] == pytest.approx(0.5)


def test_paired_gc_difference_by_hand(tmp_path):
    runs = [make_run(tmp_path, "b", "none", 0, 0, [1, 0, 0, 0]), make_run(tmp_path, "m", "l,g,s", 7, 0, [1, 1, 0, 1])]
    d = build_report(runs).rows[1].delta["valid_seen"]
    assert d["SR"][0] == pytest.approx(0.5)
    assert d["GC"][0] == pytest.approx((7 - 5) / 8)  # conditions met 2+2+1+2 against 2+1+1+1, of 8
    assert d["GC"][1] <= d["GC"][0] <= d["GC"][2]


def test_report_of_copied_runs_is_identical(grid, tmp_path):
    out1 = tmp_path / "r1"
    files1 = write_report(build_report(grid), out1)
    copies = []
    for d in grid:
        dst = tmp_path / "copy" / Path(d).name
        shutil.copytree(d, dst)
        copies.append(dst)
    out2 = tmp_path / "r2"
    files2 = write_report(build_report(copies), out2)
    assert [f.name for f in files1] == [f.name for f in files2]
    assert {"report.md", "report.csv", "report.tex", "alpha.png", "sr.png"} <= {f.name for f in files1}
    for a, b in zip(files1, files2):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_markdown_marks_best_and_f1(grid):
    md = render_markdown(build_report(grid))
    assert "**" in md and "Table 4 analog" in md and "ground-truth count | 10" in md
    assert "| 0.600 ± 0.100 |" in md  # PickupObject F1 0.5, 0.6, 0.7 over the three seeds


def test_bad_run_dir_is_named(tmp_path):
    (tmp_path / "x").mkdir()
    with pytest.raises(ReportError, match="config.toml"):
        read_run(tmp_path / "x")
    with pytest.raises(ReportError, match="unknown format"):
        write_report(build_report([]), tmp_path / "o", ("pdf",))


def test_optimizer_settings_and_differences(tmp_path):
    runs = [make_run(tmp_path, "b", "none", 0, 0, [1, 0]), make_run(tmp_path, "m", "l,g,s", 7, 0, [1, 1]),
            make_run(tmp_path, "v", "l,g,s", 7, 0, [0, 1], optimizer="villa")]
    rep = build_report(runs)
    assert [r.condition.optimizer for r in rep.rows] == ["-", "mat", "villa"]
    assert rep.shared == {"epochs": "1", "lm.name": "tiny"} and rep.varying == []
    assert "`lm.name=tiny`" in render_markdown(rep)
    rep = build_report(runs + [make_run(tmp_path, "w", "l,g,s", 7, 1, [0, 1], lm="bert-base-uncased")])
    assert rep.varying == ["lm.name"] and "Runs also differ in" in render_markdown(rep)
    newer = runs[1] / "config.toml"  # a setting newer than the other runs, at its default: no difference
    newer.write_text(newer.read_text().replace("[adversarial]", '[model]\nlm_readout = "cls"\n[adversarial]'))
    assert build_report(runs).varying == []
    newer.write_text(newer.read_text().replace('lm_readout = "cls"', 'lm_readout = "mean"'))
    assert build_report(runs).varying == ["model.lm_readout"]


def test_literal_step_runs_are_their_own_rows(tmp_path):
    runs = [make_run(tmp_path, "b", "none", 0, 0, [1, 0]), make_run(tmp_path, "m", "l,g,s", 7, 0, [1, 1]),
            make_run(tmp_path, "u", "l,g,s", 7, 0, [0, 1], literal=False)]
    rep = build_report(runs)
    assert [r.condition.label for r in rep.rows] == ["HLSM (no perturbation)", "MAT δ={l,g,s} α=7",
                                                     "MAT δ={l,g,s} α=7, η-scaled step"]
    assert rep.varying == []
    old = runs[2] / "config.toml"  # a run from before `step`: literal_step = false, absolute ε
    old.write_text(old.read_text().replace('step = "scaled"', "literal_step = false\nepsilon = 1.0"))
    assert read_run(runs[2]).condition.label == "MAT δ={l,g,s} α=7, η-scaled step, ε abs=1"


def test_unfinished_or_broken_runs_are_left_out_and_named(grid, tmp_path):
    (tmp_path / "training").mkdir()
    (tmp_path / "training" / "config.toml").write_text('seed = 0\n[adversarial]\nperturb = "g,s"\nalpha = 7\n')
    broken = make_run(tmp_path, "broken", "l,s", 7, 0, [1, 0])
    (broken / "eval" / "valid_seen" / "results.json").write_text("{trunc")
    rep = build_report([*grid, tmp_path / "training", broken])
    write_report(rep, tmp_path / "out", ("md",))
    skipped = rep.skipped
    assert len(skipped) == 2 and "no eval/<split>/results.json" in skipped[0] and "results.json" in skipped[1]
    md = (tmp_path / "out" / "report.md").read_text()
    assert "**Left out**" in md and len(build_report(grid).rows) == 3
    with pytest.raises(ReportError, match="no readable run directory"):
        build_report([tmp_path / "training"])


def test_intervals_cover_the_spread_between_seeds(tmp_path):
    """Seeds differ by 30 points. A 10-point difference is inside that noise unless the same seeds
    (same initial weights and data order) show it every time."""
    def runs(prefix: str, perturb: str, rates: list[int], first_seed: int = 0) -> list[Path]:
        return [make_run(tmp_path, f"{prefix}{i}", perturb, 7, first_seed + i, [1] * r + [0] * (100 - r))
                for i, r in enumerate(rates)]

    base = runs("b", "none", [20, 50, 80])
    other_seeds = build_report(base + runs("o", "l,g,s", [30, 60, 90], first_seed=3))
    d, lo, hi, _ = other_seeds.rows[1].delta["valid_unseen"]["SR"]
    assert d == pytest.approx(0.10) and lo < 0 < hi
    same_seeds = build_report(base + runs("m", "l,g,s", [30, 60, 90]))
    d, lo, hi, p = same_seeds.rows[1].delta["valid_unseen"]["SR"]
    assert d == pytest.approx(0.10) and lo > 0 and p < 0.05
    mixed = build_report(base + runs("x", "l,g,s", [60, 30, 90]))  # +40, -20, +10 on the same seeds
    d, lo, hi, _ = mixed.rows[1].delta["valid_unseen"]["SR"]
    assert d == pytest.approx(0.10) and lo < 0 < hi
    cell = other_seeds.rows[0].cells["valid_unseen"]["SR"]
    assert cell.hi - cell.lo > 0.3  # the row's own interval spans the seeds, not just the episodes


def test_a_run_missing_one_split_is_left_out_not_the_split(grid, tmp_path):
    half = make_run(tmp_path, "half", "g,s", 7, 0, [1, 0])
    (half / "eval" / "valid_unseen" / "results.json").unlink()
    rep = build_report([*grid, half])
    write_report(rep, tmp_path / "out", ("md",))
    assert rep.skipped == [f"{half}: no eval/valid_unseen/results.json"]
    md = (tmp_path / "out" / "report.md").read_text()
    assert "valid unseen SR" in md and "δ={g,s}" not in md.split("**Left out**")[0]


def test_mat_diagnostics_are_the_last_tenth_of_steps_per_row(tmp_path):
    runs = [make_run(tmp_path, "b", "none", 0, 0, [1, 0]), make_run(tmp_path, "m", "l,g,s", 7, 0, [1, 1])]
    lines = [{"step": i + 1, "delta_ratio_l": 0.0 if i < 18 else 0.2, "delta_ratio_g": 0.1, "delta_ratio_s": 0.3,
              "adv_gain": float(i), "kl": 1e-3} for i in range(20)]
    (runs[1] / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    rep = build_report(runs)
    assert rep.rows[0].runs[0].diagnostics == {}
    d = rep.rows[1].runs[0].diagnostics
    assert d["delta_ratio_l"] == pytest.approx(0.2) and d["adv_gain"] == pytest.approx(18.5)  # steps 19 and 20
    md = render_markdown(rep)
    assert "MAT diagnostics" in md and "| MAT δ={l,g,s} α=7 | 0.2 | 0.1 | 0.3 | 18.5 | 0.001 |" in md
    assert "MAT diagnostics" not in render_markdown(rep, settings=False)


def test_archived_runs_report_the_same_and_are_slim(grid, tmp_path):
    from alfredmat.report import archive_runs

    for i, d in enumerate(grid):  # what an evaluation also writes, and the archive leaves out
        res = json.loads((d / "eval" / "valid_unseen" / "results.json").read_text())
        for ep in res["successes"] + res["failures"]:
            ep["actions"] = ["MoveAhead"] * 200
        (d / "eval" / "valid_unseen" / "results.json").write_text(json.dumps(res))
        for split in ("valid_seen", "valid_unseen"):  # an evaluation under perception noise, with its totals
            noisy = json.loads((d / "eval" / split / "results.json").read_text())
            noisy["failures"] += noisy["successes"][:1]
            noisy["successes"] = noisy["successes"][1:]
            noisy["perception"] = {"totals": {"missed_fraction": 0.1 * (i + 1)}, "profile": {"name": "low"}}
            (d / "eval-low" / split).mkdir(parents=True)
            (d / "eval-low" / split / "results.json").write_text(json.dumps(noisy))
        (d / "metrics.jsonl").write_text("".join(json.dumps(
            {"step": k, "delta_ratio_l": 0.03 * (i % 3 > 0), "delta_ratio_g": 0.03, "delta_ratio_s": 0.03,
             "adv_gain": 0.1 * k, "kl": 1e-3, "loss": 1.0}) + "\n" for k in range(50)))
    rep = build_report(grid)
    archived = archive_runs(rep, tmp_path / "archive")
    assert sorted(a.name for a in archived) == sorted(d.name for d in grid)
    assert not any((a / "metrics.jsonl").exists() for a in archived)
    curve = json.loads((archived[0] / "curve.json").read_text())  # the curve in 50-step means, not the 50 lines
    assert [(p["step"], p["steps"]) for p in curve["points"]] == [(49, 50)]
    assert curve["points"][0]["adv_gain"] == pytest.approx(sum(0.1 * k for k in range(50)) / 50)
    assert rep.robustness is not None and all((a / "eval-low" / "valid_seen" / "results.json").is_file() for a in archived)
    files1 = write_report(rep, tmp_path / "r1")
    files2 = write_report(build_report(archived), tmp_path / "r2")
    for a, b in zip(files1, files2):
        assert a.read_bytes() == b.read_bytes(), a.name
    size = sum(f.stat().st_size for f in (tmp_path / "archive").rglob("*") if f.is_file())
    assert size < sum(f.stat().st_size for d in grid for f in d.rglob("*") if f.is_file()) / 3


def test_table4_shows_the_papers_values_beside_each_row(grid):
    md = render_markdown(build_report(grid))
    table4 = md[md.index("## Table 4 analog"):]
    assert "| *paper's Table 4: F1* | *0.963* | *0.963* | *0.905* | *0.998* | *0.981* | *0.998* | *0.890* |" in table4
    assert "*1348*" in table4 and "*110*" in table4


def test_settings_name_only_what_acted_and_epochs_as_a_bound(tmp_path):
    """A frozen-MiniLM run stopped by max_steps: the tiny model's shape and the expert's navigation
    choice did nothing, and `epochs = 6` was only an upper bound."""
    runs = [make_run(tmp_path, "b", "none", 0, 0, [1, 0], lm="minilm"), make_run(tmp_path, "m", "l,g,s", 7, 0, [1, 1], lm="minilm")]
    for d in runs:
        cfg = (d / "config.toml").read_text().replace("epochs = 1\n", "epochs = 6\nmax_steps = 2000\n")
        (d / "config.toml").write_text(cfg.replace('name = "minilm"\n', 'name = "minilm"\n[lm.tiny]\nhidden = 128\n'))
        (d / "eval" / "valid_unseen" / "config.toml").write_text('policy = "model"\nexpert_nav = "expert"\nevery = 1\n')
    shared = build_report(runs).shared
    assert not any(k.startswith("lm.tiny.") for k in shared) and "eval.expert_nav" not in shared
    assert shared["max_steps"] == "2000" and shared["eval.policy"] == "model" and shared["eval.every"] == "1"
    assert shared["epochs"].startswith("6 (a bound: max_steps=2000")
    tiny = make_run(tmp_path, "t", "none", 0, 1, [1, 0])  # with the tiny model its shape is a setting
    (tiny / "config.toml").write_text((tiny / "config.toml").read_text().replace(
        'name = "tiny"\n', 'name = "tiny"\n[lm.tiny]\nhidden = 128\n'))
    assert build_report([tiny]).shared["lm.tiny.hidden"] == "128" and build_report([tiny]).shared["epochs"] == "1"


def test_detectable_difference_is_not_claimed_when_nothing_varied(tmp_path):
    """Both rows at SR 0 and the same GC on every episode: SE 0, so the MDD is `n/a`, not `≥ 0.0`."""
    runs = [make_run(tmp_path, "b", "none", 0, 0, [0, 0, 0]), make_run(tmp_path, "m", "l,g,s", 7, 0, [0, 0, 0])]
    md = render_markdown(build_report(runs))
    table = md.split("what this design can detect")[1].split("\n\n")[2]
    assert "n/a" in table and "≥ 0.0" not in table
    rows = [r for r in csv.DictReader(io.StringIO(render_csv(build_report(runs)))) if r["delta_se"]]
    zero = [r for r in rows if float(r["delta_se"]) == 0.0]
    assert zero and all(r["mdd"] == "" for r in zero)  # the csv claims no zero MDD either


def test_baseline_option_compares_every_row_with_the_named_row(tmp_path):
    """`--baseline mat-lgs-a7`: each Δ is the row's mean success minus full MAT's on the same episodes
    (computed here from the successes written), HLSM included; the MAT row has none; a wrong name fails."""
    rng = np.random.default_rng(1)
    outcomes = {name: [list(rng.random(30) < p) for _ in range(2)] for name, p in
                (("hlsm", 0.3), ("mat", 0.6), ("nos", 0.45))}
    dirs = []
    for seed in range(2):
        dirs.append(make_run(tmp_path, f"hlsm-s{seed}", "none", 0, seed, outcomes["hlsm"][seed]))
        dirs.append(make_run(tmp_path, f"mat-s{seed}", "l,g,s", 7, seed, outcomes["mat"][seed]))
        dirs.append(make_run(tmp_path, f"nos-s{seed}", "l,g", 7, seed, outcomes["nos"][seed]))
    rep = build_report(dirs, baseline="mat-lgs-a7")
    by = {r.condition.name: r for r in rep.rows}
    assert not by["mat-lgs-a7"].delta and not by["mat-lgs-a7"].detectable
    mat_rate = np.mean(outcomes["mat"])
    for name, key in (("hlsm", "hlsm"), ("mat-lg-a7", "nos")):
        want = np.mean(outcomes[key]) - mat_rate
        assert by[name].delta["valid_unseen"]["SR"][0] == pytest.approx(want)
        assert by[name].detectable["valid_unseen"]["SR"].mdd > 0
    assert "Δ = difference to the baseline (MAT δ={l,g,s} α=7)" in render_markdown(rep)
    default = build_report(dirs)
    assert default.rows[1].delta["valid_unseen"]["SR"][0] == pytest.approx(mat_rate - np.mean(outcomes["hlsm"]))
    with pytest.raises(ReportError, match="--baseline mat-lgs-a9: no row of that name"):
        build_report(dirs, baseline="mat-lgs-a9")
