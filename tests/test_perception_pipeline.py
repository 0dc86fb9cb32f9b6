"""Perception profiles through the pipeline: noisy shards keep the expert's targets and are the maps the
noisy evaluation builds; eval records the profile and what it did; bad profiles are one-line errors;
the grid evaluates every cell under every profile; the report adds the robustness table and plot."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from test_report import make_run

from alfredmat.evaluate.job import EvalConfig, run
from alfredmat.preprocess.run import PreprocessConfig
from alfredmat.preprocess.run import run as preprocess


def _subgoals(split_dir: Path) -> list[dict]:
    files = sorted(split_dir.glob("subgoals-*.parquet"))
    rows = pa.concat_tables([pq.read_table(f) for f in files]).to_pylist()
    return sorted(rows, key=lambda r: (r["task_id"], r["subgoal_index"]))


@pytest.fixture(scope="module")
def noisy_shards(tiny_alfred, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("noisy-shards")
    preprocess(PreprocessConfig(str(tiny_alfred[0]), str(out), workers=1, show_progress=False, perception="high",
                                perception_seed=3))
    return out


def test_noisy_shards_keep_the_expert_targets_and_record_the_profile(tiny_alfred, noisy_shards) -> None:
    oracle_dir, noisy_dir = tiny_alfred[1] / "valid_seen", noisy_shards / "valid_seen"
    oracle, noisy = _subgoals(oracle_dir), _subgoals(noisy_dir)
    assert len(oracle) == len(noisy) > 5
    targets = ("task_id", "subgoal_index", "action", "argument_class", "argument_object_id", "low_idx", "pose_x",
               "pose_z", "pose_rotation", "pose_horizon", "mask_voxels", "held_class")
    assert all(all(a[k] == b[k] for k in targets) for a, b in zip(oracle, noisy))
    differ = sum(a["state_voxels"] != b["state_voxels"] or a["state_classes"] != b["state_classes"]
                 for a, b in zip(oracle, noisy))
    assert differ > len(oracle) / 2
    m = json.loads((noisy_dir / "manifest.json").read_text())
    assert m["perception"]["profile"] == "high" and m["perception"]["seed"] == 3
    assert m["perception"]["params"]["depth_error"] == 0.14 and m["config"]["perception"] == "high"
    plain = json.loads((oracle_dir / "manifest.json").read_text())
    assert "perception" not in plain and "perception" not in plain["config"]  # format 2.0's manifest, unchanged


def test_rerun_with_another_profile_rebuilds_the_shards(tiny_alfred, tmp_path) -> None:
    out = tmp_path / "s"
    preprocess(PreprocessConfig(str(tiny_alfred[0]), str(out), ("valid_seen",), workers=1, show_progress=False))
    assert _subgoals(out / "valid_seen") == _subgoals(tiny_alfred[1] / "valid_seen")
    preprocess(PreprocessConfig(str(tiny_alfred[0]), str(out), ("valid_seen",), workers=1, show_progress=False,
                                perception="medium"))
    assert _subgoals(out / "valid_seen") != _subgoals(tiny_alfred[1] / "valid_seen")
    assert json.loads((out / "valid_seen" / "manifest.json").read_text())["perception"]["profile"] == "medium"


def test_noisy_replay_reproduces_the_noisy_shard_rows(tiny_alfred, noisy_shards, tmp_path) -> None:
    """One observation model under noise too: the expert's replay evaluated with the shards' profile and seed
    rebuilds every row of the noisy shards (repeat 0, the episode preprocessing draws its noise as)."""
    d = tmp_path / "replay"
    res = run(EvalConfig(str(tiny_alfred[0]), "seen", str(d), expert_nav="replay", dump_observations=True,
                         shards=str(noisy_shards / "valid_seen"), perception="high", perception_seed=3))
    assert res["results"]["all"]["success"]["success_rate"] == 1.0  # the world judges the truth: the expert succeeds
    rows = {(r["task_id"], r["subgoal_index"]): r for r in _subgoals(noisy_shards / "valid_seen")}
    checked = 0
    for f in (d / "observations").glob("*_0.jsonl"):
        task_id = f.stem.rsplit("_", 1)[0]
        for line in f.read_text().splitlines():
            o = json.loads(line)
            r = rows[(task_id, o["subgoal_index"])]
            assert all(list(r[c]) == o[c] for c in ("state_voxels", "state_classes", "state_floor")), task_id
            checked += 1
    assert checked == len(rows)


def test_eval_records_the_profile_and_its_noise(tiny_alfred, tmp_path) -> None:
    root, shards = tiny_alfred
    noisy = run(EvalConfig(str(root), "unseen", str(tmp_path / "n"), expert_nav="computed", perception="medium"))
    cfg = noisy["config"]
    assert cfg["perception"] == "medium" and cfg["perception_profile"]["confusion_rate"] == 0.15
    p = noisy["perception"]
    assert p["profile"] == "medium" and p["params"]["mask_bleed"] == 0.25 and p["episodes"] == 9
    assert p["totals"]["missed"] > 0 and p["totals"]["in_view"] > p["totals"]["missed"]
    lines = [json.loads(x) for x in (tmp_path / "n" / "episodes.jsonl").read_text().splitlines()]
    assert all(x["perception"]["observations"] > 0 for x in lines)
    plain = run(EvalConfig(str(root), "unseen", str(tmp_path / "o"), expert_nav="computed", perception="oracle"))
    assert "perception" not in plain
    assert not any("perception" in json.loads(x) for x in (tmp_path / "o" / "episodes.jsonl").read_text().splitlines())
    ident = json.loads((tmp_path / "o" / "identity.json").read_text())
    assert not any(k.startswith("perception") for k in ident)  # evaluations made before profiles still resume
    default = run(EvalConfig(str(root), "unseen", str(tmp_path / "d"), expert_nav="computed"))
    assert (tmp_path / "d" / "episodes.jsonl").read_bytes() == (tmp_path / "o" / "episodes.jsonl").read_bytes()
    assert default["results"] == plain["results"]


def test_bad_profiles_are_one_line_errors(tmp_path) -> None:
    from typer.testing import CliRunner

    from alfredmat.cli import app

    bad = tmp_path / "bad.toml"
    bad.write_text("depth_error = 3\n")
    r = CliRunner().invoke(app, ["eval", "--policy", "expert", "--alfred-root", str(tmp_path), "--out",
                                 str(tmp_path / "o"), "--perception", str(bad)])
    assert r.exit_code == 2 and r.output.strip().count("\n") == 0
    assert f"{bad}: depth_error=3: must be in [0, 1]" in r.output
    r = CliRunner().invoke(app, ["preprocess", "--alfred-root", str(tmp_path), "--out", str(tmp_path / "s"),
                                 "--perception", "blurry"])
    assert r.exit_code == 2 and "unknown perception profile 'blurry'" in r.output
    r = CliRunner().invoke(app, ["grid", "--out", str(tmp_path / "g"), "--shards", "s", "--alfred-root", "r",
                                 "--perturb", "none", "--eval-perception", f"oracle,{bad}", "--dry-run"])
    assert r.exit_code == 2 and "depth_error=3:" in r.output


def test_grid_evaluates_each_cell_under_each_profile(tiny_alfred, tmp_path) -> None:
    from test_grid import EVAL, TRAIN

    from alfredmat.grid import GridConfig, cell_commands, cell_state, run_grid

    cells = [{"perturb": "none", "alpha": 0, "optimizer": "mat"}]
    first = GridConfig(str(tmp_path / "g"), str(tiny_alfred[1]), str(tiny_alfred[0]), cells, (0,), 1, TRAIN, EVAL,
                       show_table=False)
    assert run_grid(first) == {"hlsm-s0": "done"}
    both = GridConfig(str(tmp_path / "g"), str(tiny_alfred[1]), str(tiny_alfred[0]), cells, (0,), 1, TRAIN, EVAL,
                      show_table=False, eval_perception=("oracle", "low"))
    spec = both.specs()[0]
    cmds = cell_commands(both, spec, resume=True)
    assert len(cmds) == 5 and [c[c.index("--perception") + 1] for c in cmds[3:]] == ["low", "low"]
    assert cell_state(both, spec) == "partial"  # a new profile: the cell is not done
    run_dir = tmp_path / "g" / "cells" / "hlsm-s0"
    trained_for = json.loads((run_dir / "cell.json").read_text())["seconds"]
    assert run_grid(both) == {"hlsm-s0": "done"}
    # cell.json's seconds stay the cell's total: the training's, plus the new evaluations'
    assert json.loads((run_dir / "cell.json").read_text())["seconds"] >= trained_for
    log = (tmp_path / "g" / "logs" / "hlsm-s0.log").read_text()
    assert log.count("$ alfredmat train") == 1  # no retraining, and the oracle evaluations are kept
    assert log.count("$ alfredmat eval") == 4
    for split in ("valid_seen", "valid_unseen"):
        res = json.loads((run_dir / "eval-low" / split / "results.json").read_text())
        assert res["config"]["perception"] == "low" and res["perception"]["totals"]["in_view"] > 0


def _add_profile(run: Path, name: str, successes: list[int], totals: dict | None = None) -> None:
    """A noisy evaluation of a hand-made run: eval-<name>/<split>/results.json."""
    for split in ("valid_seen", "valid_unseen"):
        res = json.loads((run / "eval" / split / "results.json").read_text())
        eps = res["successes"] + res["failures"]
        eps.sort(key=lambda e: e["trial"])
        res = {"successes": [], "failures": [], "perception": {"totals": totals or {"missed_fraction": 0.25}}}
        for e, ok in zip(eps, successes):
            res["successes" if ok else "failures"].append({**e, "completed_goal_conditions": 2 if ok else 1})
        (run / f"eval-{name}" / split).mkdir(parents=True)
        (run / f"eval-{name}" / split / "results.json").write_text(json.dumps(res))


def test_report_robustness_table_and_plot(tmp_path) -> None:
    from alfredmat.report import build_report, render_markdown, write_report

    dirs = []
    n = 40
    for seed in range(2):
        base = make_run(tmp_path, f"base-{seed}", "none", 0, seed, [i % 2 for i in range(n)])
        mat = make_run(tmp_path, f"mat-{seed}", "l,g,s", 7, seed, [i % 2 for i in range(n)])
        for name, k_base, k_mat in (("low", 3, 2), ("high", 5, 3)):  # every k-th episode succeeds
            _add_profile(base, name, [i % k_base == 0 for i in range(n)])
            _add_profile(mat, name, [i % k_mat == 0 for i in range(n)])
        dirs += [base, mat]
    rep = build_report(dirs)
    rob = rep.robustness
    assert rob is not None and rob.profiles == ["oracle", "low", "high"]
    base_i = next(i for i, r in enumerate(rep.rows) if r.condition.perturb == "none")
    mat_i = 1 - base_i
    for prof, k_base, k_mat in (("oracle", 2, 2), ("low", 3, 2), ("high", 5, 3)):
        want_base = len(range(0, n, k_base)) / n if prof != "oracle" else 0.5
        want_mat = len(range(0, n, k_mat)) / n if prof != "oracle" else 0.5
        assert rob.cells[("valid_unseen", prof, base_i)]["SR"].mean == pytest.approx(want_base)
        assert rob.cells[("valid_unseen", prof, mat_i)]["SR"].mean == pytest.approx(want_mat)
        d = rob.delta[("valid_unseen", prof, mat_i)]["SR"][0]
        assert d == pytest.approx(want_mat - want_base)
    md = render_markdown(rep)
    assert "## Robustness" in md and "| high |" in md and "25.0 %" in md
    files = {p.name for p in write_report(rep, tmp_path / "rep")}
    assert {"noise.png", "robustness.csv"} <= files
    csv_lines = (tmp_path / "rep" / "robustness.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + 2 * 3 * 2 * 2  # rows × profiles × splits × metrics
    assert build_report([make_run(tmp_path, "alone", "none", 0, 0, [1, 0])]).robustness is None


def test_report_measures_each_rows_loss_to_the_noise_against_hlsms(tmp_path) -> None:
    """The loss (oracle − profile) and its difference to HLSM's, against sums over the outcome lists."""
    from alfredmat.report import build_report, render_markdown, write_report

    n = 60
    oracle = [i % 2 == 1 for i in range(n)]
    # HLSM loses every episode i ≡ 1 (mod 4) under `high`; MAT loses i ≡ 1 (mod 12) and gains episode 0
    hlsm_high = [ok and i % 4 != 1 for i, ok in enumerate(oracle)]
    mat_high = [(ok and i % 12 != 1) or i == 0 for i, ok in enumerate(oracle)]
    dirs = []
    for seed in range(2):
        base = make_run(tmp_path, f"base-{seed}", "none", 0, seed, [int(x) for x in oracle])
        mat = make_run(tmp_path, f"mat-{seed}", "l,g,s", 7, seed, [int(x) for x in oracle])
        _add_profile(base, "high", hlsm_high)
        _add_profile(mat, "high", mat_high)
        dirs += [base, mat]
    rep = build_report(dirs)
    rob = rep.robustness
    base_i = next(i for i, r in enumerate(rep.rows) if r.condition.perturb == "none")
    mat_i = 1 - base_i
    lost_hlsm = (sum(oracle) - sum(hlsm_high)) / n  # 15 / 60
    lost_mat = (sum(oracle) - sum(mat_high)) / n  # (5 − 1) / 60
    assert rob.loss[("valid_unseen", "high", base_i)]["SR"].mean == pytest.approx(lost_hlsm)
    assert rob.loss[("valid_unseen", "high", mat_i)]["SR"].mean == pytest.approx(lost_mat)
    d, lo, hi, p = rob.loss_delta[("valid_unseen", "high", mat_i)]["SR"]
    assert d == pytest.approx(lost_mat - lost_hlsm) and lo < d < hi < 0 and p < 0.05
    # GC: make_run's episodes complete 2 of 2 conditions on success, _add_profile's 2 of 2 or 1 of 2
    gc_lost = rob.loss[("valid_unseen", "high", base_i)]["GC"].mean
    assert gc_lost == pytest.approx(sum(1 for a, b in zip(oracle, hlsm_high) if a and not b) / (2 * n))
    assert ("valid_unseen", "oracle", base_i) not in rob.loss  # the oracle loses nothing to itself
    md = render_markdown(rep)
    assert "What the noise cost" in md and f"{100 * (lost_mat - lost_hlsm):+.1f}" in md
    write_report(rep, tmp_path / "rep")
    header, *lines = (tmp_path / "rep" / "robustness.csv").read_text().splitlines()
    assert header.endswith("loss,loss_lo,loss_hi,loss_delta,loss_delta_lo,loss_delta_hi,loss_delta_p")
    assert any(",high,SR," in x and x.split(",")[-4] != "" for x in lines)


def test_noisy_replay_equals_noisy_preprocessing_on_real_data(alfred_root, tmp_path) -> None:
    """On real valid_unseen trajectories: the noisy maps of preprocessing are those of the noisy replay, the
    world still judges the truth (the expert succeeds), and the noise acts on real scenes."""
    from alfredmat.alfred.inventory import inventory_for
    from alfredmat.alfred.layout import load_layout
    from alfredmat.alfred.perception import PROFILES
    from alfredmat.alfred.splits import AlfredRoot
    from alfredmat.alfred.trajectory import read_trajectory
    from alfredmat.preprocess.samples import subgoal_rows

    ar, inventory = AlfredRoot.find(alfred_root), inventory_for(alfred_root)
    res = run(EvalConfig(str(alfred_root), "unseen", str(tmp_path), expert_nav="replay", dump_observations=True,
                         every=20, limit=24, perception="high", perception_seed=5))
    assert res["results"]["all"]["success"]["success_rate"] == 1.0
    t = res["perception"]["totals"]
    assert t["missed"] > 0 and t["confused"] > 0 and t["spurious"] > 0 and t["bleed_voxels"] > 0
    tasks = {e.task.split("/")[-1]: e.task for e in ar.episodes("valid_unseen")}
    checked = 0
    for f in sorted((tmp_path / "observations").glob("*_0.jsonl")):
        traj = read_trajectory(ar.traj_path("valid_unseen", tasks[f.stem.rsplit("_", 1)[0]]))
        rows = subgoal_rows(traj, load_layout(str(ar.layouts), traj.scene_num), inventory.static_ids(traj.scene_num),
                            PROFILES["high"], 5)
        lines = [json.loads(x) for x in f.read_text().splitlines()]
        assert len(lines) == len(rows)
        for o, r in zip(lines, rows):
            assert all(list(r[c]) == o[c] for c in ("state_voxels", "state_classes", "state_floor")), traj.task_id
            checked += 1
    assert checked >= 20
