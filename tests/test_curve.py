"""`alfredmat curve`: every checkpoint evaluated as `alfredmat eval` would, resumable, with the fit."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from alfredmat.evaluate.curve import CurveConfig, checkpoint_steps
from alfredmat.evaluate.curve import run as run_curve


@pytest.fixture(scope="module")
def curve_run(tiny_alfred: tuple[Path, Path], tmp_path_factory) -> Path:
    """A tiny-LM run of 6 steps with a checkpoint every 3 (two checkpoints)."""
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train

    out = tmp_path_factory.mktemp("curve-run") / "tiny"
    cfg = resolve_config(str(out), {"data.shards": str(tiny_alfred[1] / "train"), "lm.name": "tiny",
                                    "adversarial.perturb": "none", "max_steps": 6, "checkpoint_every": 3,
                                    "data.batch_size": 2, "progress": False, "seed": 0})
    train(cfg)
    return out


def test_curve_rows_are_the_checkpoints_own_evaluations(curve_run, tiny_alfred, tmp_path) -> None:
    """Each row's SR and GC are those of `alfredmat eval` on that checkpoint (run separately here), its epoch
    is step / ⌈annotations / batch⌉, the fit is scored on the training shards; a second call evaluates nothing."""
    from alfredmat.evaluate.job import EvalConfig
    from alfredmat.evaluate.job import run as evaluate

    root, shards = tiny_alfred
    assert [s for s, _ in checkpoint_steps(curve_run)] == [3, 6]
    rows = run_curve(CurveConfig(str(curve_run), str(root), fit_episodes=4))
    annotations = json.loads((shards / "train" / "manifest.json").read_text())["counts"]["annotations"]
    per_epoch = -(-annotations // 2)
    assert [(r["step"], r["epoch"]) for r in rows] == [(3, round(3 / per_epoch, 3)), (6, round(6 / per_epoch, 3))]
    for row, (step, ckpt) in zip(rows, checkpoint_steps(curve_run)):
        for split in ("valid_seen", "valid_unseen"):
            alone = evaluate(EvalConfig(str(root), split, str(tmp_path / f"{step}-{split}"), "model",
                                        run=str(curve_run), checkpoint=str(ckpt)))["results"]["all"]
            assert row[f"{split}_sr"] == alone["success"]["success_rate"]
            assert row[f"{split}_gc"] == alone["goal_condition_success"]["goal_condition_success_rate"]
        assert row["fit_episodes"] == 4 and 0.0 <= row["fit_type_acc"] <= 1.0
    with (curve_run / "curve" / "curve.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [int(r["step"]) for r in table] == [3, 6] and (curve_run / "curve" / "curve.png").stat().st_size > 0
    stamps = {p: p.stat().st_mtime_ns for p in (curve_run / "curve").rglob("results.json")}
    assert len(stamps) == 4
    run_curve(CurveConfig(str(curve_run), str(root), fit_episodes=4))
    assert {p: p.stat().st_mtime_ns for p in (curve_run / "curve").rglob("results.json")} == stamps
    with pytest.raises(ValueError, match="evaluated with --every 1"):  # another subset is not mixed in silently
        run_curve(CurveConfig(str(curve_run), str(root), fit_episodes=4, every=2))
    rows = run_curve(CurveConfig(str(curve_run), str(root), fit_episodes=2))  # another fit size is scored again
    assert [r["fit_episodes"] for r in rows] == [2, 2]


def test_last_checkpoint_reuses_the_runs_own_evaluation(curve_run, tiny_alfred, tmp_path) -> None:
    """`--checkpoints last` on an evaluated run (a grid cell) scores only the fit: its row is eval/<split>'s
    own result and the report reads the fit; an evaluation older than the checkpoint is not taken for it."""
    import os
    import shutil

    from alfredmat.evaluate.job import EvalConfig
    from alfredmat.evaluate.job import run as evaluate
    from alfredmat.report import read_run

    root, _ = tiny_alfred
    cell = tmp_path / "cell"
    shutil.copytree(curve_run, cell, ignore=shutil.ignore_patterns("curve"))
    own = {s: evaluate(EvalConfig(str(root), s, str(cell / "eval" / s), "model", run=str(cell)))["results"]["all"]
           for s in ("valid_seen", "valid_unseen")}
    rows = run_curve(CurveConfig(str(cell), str(root), fit_episodes=4, checkpoints="last"))
    assert [r["step"] for r in rows] == [6]
    assert rows[0]["valid_unseen_sr"] == own["valid_unseen"]["success"]["success_rate"]
    assert not list((cell / "curve").rglob("results.json"))  # nothing evaluated again
    assert read_run(cell).fit["episodes"] == 4
    ckpt = cell / "checkpoints" / "step_00000006" / "checkpoint.pt"
    later = (cell / "eval" / "valid_seen" / "results.json").stat().st_mtime + 60
    os.utime(ckpt, (later, later))  # the checkpoint now looks newer than the evaluation that read "the last"
    run_curve(CurveConfig(str(cell), str(root), fit_episodes=4, checkpoints="last"))
    assert len(list((cell / "curve").rglob("results.json"))) == 2


def test_a_cell_at_a_checkpoint_reports_as_the_checkpoints_own_run(tiny_alfred, tmp_path) -> None:
    """tools/cell_at_checkpoint.py: the cell made from epoch 1 of a 2-epoch run reads like a 1-epoch run (its
    config, its steps' metrics once each, the curve's evaluations and fit); a step inside an epoch is refused."""
    import importlib.util
    import sys

    from alfredmat.report import read_run
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train

    spec = importlib.util.spec_from_file_location("cell_at_checkpoint", Path(__file__).parents[1] / "tools" / "cell_at_checkpoint.py")
    tool = importlib.util.module_from_spec(spec)
    sys.modules["cell_at_checkpoint"] = tool
    spec.loader.exec_module(tool)
    root, shards = tiny_alfred
    annotations = json.loads((shards / "train" / "manifest.json").read_text())["counts"]["annotations"]
    per_epoch = -(-annotations // 8)
    long = tmp_path / "long"
    train(resolve_config(str(long), {"data.shards": str(shards / "train"), "lm.name": "tiny", "epochs": 2,
                                     "adversarial.perturb": "none", "checkpoint_every": per_epoch,
                                     "data.batch_size": 8, "progress": False, "seed": 0}))
    with (long / "metrics.jsonl").open("a") as f:  # a resumed run repeats a step: the later line is kept
        f.write(json.dumps({"step": 1, "loss": -1.0}) + "\n")
    run_curve(CurveConfig(str(long), str(root), fit_episodes=4))
    cell = tool.make_cell(long, per_epoch, tmp_path / "cell")
    read = read_run(cell)
    assert read.seed == 0 and read.fit["episodes"] == 4
    steps = [json.loads(line)["step"] for line in (cell / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, per_epoch + 1))
    assert json.loads((cell / "metrics.jsonl").read_text().splitlines()[0])["loss"] == -1.0
    cfg = (cell / "config.toml").read_text()
    assert "epochs = 1\n" in cfg and "max_steps = 0\n" in cfg
    same = json.loads((long / "curve" / f"step_{per_epoch:08d}" / "valid_unseen" / "results.json").read_text())
    assert json.loads((cell / "eval" / "valid_unseen" / "results.json").read_text()) == same
    if per_epoch > 1:
        with pytest.raises(SystemExit, match="not the end of an epoch"):
            tool.make_cell(long, 1, tmp_path / "other")
