"""`alfredmat grid`: cells run as real train + eval processes on a tiny generated ALFRED."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from alfredmat.condition import Condition
from alfredmat.grid import PRESETS, CellSpec, GridConfig, cell_commands, run_grid

TRAIN = ("--lm", "tiny", "--max-steps", "2", "--batch-size", "2", "--no-progress")
EVAL = ("--limit", "2", "--no-progress")


def _cfg(out: Path, data: tuple[Path, Path], cells: list[dict], **kw) -> GridConfig:
    return GridConfig(str(out), str(data[1]), str(data[0]), cells, (0,), 1, TRAIN, EVAL, show_table=False, **kw)


def test_presets_and_commands(tmp_path):
    cfg = GridConfig(str(tmp_path), "shards", "root", PRESETS["paper-table3"], (0, 1, 2))
    specs = cfg.specs()
    assert len(specs) == 21 and len({s.name for s in specs}) == 21  # 7 rows: HLSM, MAT, VILLA, 3 ablations, R-Drop
    assert any(s.condition.optimizer == "rdrop" for s in specs)
    assert len(GridConfig(str(tmp_path), "s", "r", PRESETS["paper-alpha"], (0, 1, 2)).specs()) == 18  # α 1..11
    train, seen, unseen = cell_commands(cfg, CellSpec(Condition("g,s", 7, "mat"), 1), resume=False)
    assert train[:2] == ["alfredmat", "train"] and "--resume" not in train
    assert train[train.index("--perturb") + 1] == "g,s" and train[train.index("--alpha") + 1] == "7"
    assert seen[seen.index("--split") + 1] == "seen" and unseen[unseen.index("--split") + 1] == "unseen"
    assert "--alpha" not in cell_commands(cfg, CellSpec(Condition("none", 0, "mat"), 0), resume=True)[0]


def test_task_mode_evaluations_get_one_worker_per_thread_of_the_cell(tmp_path, monkeypatch):
    """Each cell's task-mode evaluations share their episodes out over the cell's threads, one process each;
    a --workers in the eval args wins; the subgoal mode (one process) gets none."""
    from alfredmat.grid.cells import eval_workers

    assert eval_workers(1, {}, cores=2) == 2 and eval_workers(2, {}, cores=8) == 4 and eval_workers(3, {}, cores=2) == 1
    assert eval_workers(1, {"OMP_NUM_THREADS": "3"}, cores=8) == 3
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    cfg = GridConfig(str(tmp_path), "shards", "root", [{"perturb": "none", "alpha": 0, "optimizer": "mat"}], (0,),
                     eval_subgoals="all")
    train, *evals = cell_commands(cfg, cfg.specs()[0], resume=False)
    assert "--workers" not in train
    assert [e[e.index("--workers") + 1] for e in evals if "--subgoals" not in e] == ["2", "2"]
    assert sum("--subgoals" in e for e in evals) == 2 and all("--workers" not in e for e in evals if "--subgoals" in e)
    own = GridConfig(str(tmp_path), "shards", "root", cfg.cells, (0,), eval_args=("--workers", "1"))
    assert all(e.count("--workers") == 1 and e[e.index("--workers") + 1] == "1"
               for e in cell_commands(own, own.specs()[0], resume=False)[1:])


def test_failing_cell_does_not_stop_the_grid(tiny_alfred, tmp_path):
    cells = [{"perturb": "l,g,s", "alpha": 0, "optimizer": "mat"}, {"perturb": "none", "alpha": 0, "optimizer": "mat"}]
    results = run_grid(_cfg(tmp_path / "g", tiny_alfred, cells))
    assert results == {"mat-lgs-a0-s0": "failed", "hlsm-s0": "done"}
    rec = json.loads((tmp_path / "g/cells/mat-lgs-a0-s0/cell.json").read_text())
    assert rec["status"] == "failed" and "exited" in rec["error"]
    assert (tmp_path / "g/cells/hlsm-s0/eval/valid_unseen/results.json").is_file()
    assert (tmp_path / "g/commands/hlsm-s0.sh").read_text().count("alfredmat ") == 3
    assert sorted(p.name for p in (tmp_path / "g/cells").iterdir()) == ["hlsm-s0", "mat-lgs-a0-s0"]


def test_interrupted_grid_resumes_without_redoing_finished_cells(tiny_alfred, tmp_path):
    out = tmp_path / "g"
    args = [sys.executable, "-m", "alfredmat", "grid", "--out", str(out), "--shards", str(tiny_alfred[1]),
            "--alfred-root", str(tiny_alfred[0]), "--perturb", "none", "--perturb", "l,g,s", "--alpha", "1",
            "--train-args", " ".join(TRAIN), "--eval-args", " ".join(EVAL)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    first = out / "cells" / "hlsm-s0"
    deadline = time.time() + 300
    while time.time() < deadline and not (first / "cell.json").is_file():
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert json.loads((first / "cell.json").read_text())["status"] == "done"
    kept = {p: p.stat().st_mtime_ns for p in first.rglob("*") if p.is_file()}
    second = out / "cells" / "mat-lgs-a1-s0"
    assert not (second / "eval" / "valid_unseen" / "results.json").exists()
    done = subprocess.run(args, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert {p: p.stat().st_mtime_ns for p in first.rglob("*") if p.is_file()} == kept
    assert (second / "eval" / "valid_unseen" / "results.json").is_file()
    assert (out / "logs" / "hlsm-s0.log").read_text().count("$ alfredmat train") == 1
    record = json.loads((out / "grid.json").read_text())
    assert len(record["invocations"]) == 2 and record["cells"] == ["hlsm-s0", "mat-lgs-a1-s0"]
    assert json.loads((out / "status.json").read_text()) == {"hlsm-s0": "done", "mat-lgs-a1-s0": "done"}


def test_a_stop_request_saves_the_training_step_and_a_rerun_continues(tiny_alfred, tmp_path):
    """A stop request during a cell's training reaches its `train` (the grid passes it on): the step is saved,
    the cell is recorded as stopped, no evaluation starts; the rerun resumes the training and finishes."""
    import threading

    from alfredmat.util.interrupt import StopRequest

    train = ("--lm", "tiny", "--max-steps", "100", "--batch-size", "2", "--no-progress")
    cfg = GridConfig(str(tmp_path / "g"), str(tiny_alfred[1]), str(tiny_alfred[0]),
                     [{"perturb": "none", "alpha": 0, "optimizer": "mat"}], (0,), 1, train, EVAL, show_table=False)
    cell, stop = tmp_path / "g" / "cells" / "hlsm-s0", StopRequest()

    def request_a_stop_once_training() -> None:  # as the CLI's signal handler does, from another thread here
        metrics, deadline = cell / "metrics.jsonl", time.time() + 300
        while time.time() < deadline and not (metrics.is_file() and len(metrics.read_text().splitlines()) >= 3):
            time.sleep(0.01)
        stop.signal, stop.at = signal.SIGTERM, time.monotonic()
        for listener in stop.listeners:
            listener(signal.SIGTERM)

    watcher = threading.Thread(target=request_a_stop_once_training)
    watcher.start()
    assert run_grid(cfg, stop) == {"hlsm-s0": "stopped"}
    watcher.join()
    record = json.loads((cell / "cell.json").read_text())
    assert record["status"] == "stopped" and "SIGTERM" in record["error"] and "train" in record["error"]
    saved = int((cell / "checkpoints" / "last").read_text().strip()[5:])
    assert saved >= 3 and not (cell / "eval").exists()
    assert run_grid(cfg) == {"hlsm-s0": "done"}
    assert json.loads((cell / "cell.json").read_text())["seconds"] > record["seconds"]  # the total, both tries
    steps = [json.loads(line)["step"] for line in (cell / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, steps[-1] + 1)) and steps[-1] > saved  # one epoch of the mini-ALFRED
    assert [json.loads(line)["step"] for line in (cell / "starts.jsonl").read_text().splitlines()] == [0, saved]
    assert (cell / "eval" / "valid_unseen" / "results.json").is_file()


def test_parallel_cells_share_the_cores_out():
    from alfredmat.grid import child_env

    assert child_env(2, {}, cores=2)["OMP_NUM_THREADS"] == "1"
    assert child_env(2, {}, cores=8)["OMP_NUM_THREADS"] == "4"
    assert child_env(4, {}, cores=2)["OMP_NUM_THREADS"] == "1"
    assert "OMP_NUM_THREADS" not in child_env(1, {}, cores=2)
    assert child_env(2, {"OMP_NUM_THREADS": "3"}, cores=2)["OMP_NUM_THREADS"] == "3"


def test_step_axis_names_cells_and_passes_the_flag(tmp_path):
    cfg = GridConfig(str(tmp_path), "s", "r", PRESETS["paper-table3"][:2], (0,), steps=("literal", "scaled"))
    names = [s.name for s in cfg.specs()]
    assert names == ["hlsm-s0", "mat-lgs-a7-s0", "mat-lgs-a7-eta-s0"]  # the baseline has no step
    train = cell_commands(cfg, cfg.specs()[2], resume=False)[0]
    assert train[train.index("--step") + 1] == "scaled"
    assert cell_commands(cfg, cfg.specs()[1], False)[0][train.index("--step") + 1] == "literal"
    assert "--step" not in cell_commands(cfg, cfg.specs()[0], False)[0]
    with pytest.raises(ValueError, match="step"):
        GridConfig(str(tmp_path), "s", "r", PRESETS["paper-alpha"], (0,), steps=("unit",))


def test_default_step_is_the_paper_unit_step_and_epsilon_preset_names_its_ratios(tmp_path):
    cfg = GridConfig(str(tmp_path), "s", "r", PRESETS["paper-epsilon"], (0,))
    specs = cfg.specs()
    assert {s.condition.step for s in specs} == {"literal"}
    assert [s.name for s in specs] == ["hlsm-s0"] + [f"mat-lgs-a7-r{r}-s0" for r in ("0.01", "0.03", "0.1", "0.3", "1")]
    train = cell_commands(cfg, specs[2], resume=False)[0]
    assert train[train.index("--epsilon-ratio") + 1] == "0.03"


def test_a_cell_evaluated_outside_the_grid_is_recorded_done_with_its_seconds(tmp_path):
    """A grid stopped during a cell's evaluations, whose evaluations were then run by hand: the rerun keeps the
    cell (nothing runs) and its cell.json says done, with the seconds the stopped record had."""
    from alfredmat.grid.cells import eval_results, write_cell_record

    cfg = GridConfig(str(tmp_path / "g"), "no-shards", "no-root", [{"perturb": "none", "alpha": 0, "optimizer": "mat"}],
                     (0,), 1, TRAIN, EVAL, show_table=False)
    spec = cfg.specs()[0]
    cell = tmp_path / "g" / "cells" / spec.name
    cell.mkdir(parents=True)
    write_cell_record(cell, "stopped", "stopped by SIGTERM during `alfredmat eval`", 1234.5, spec)
    for result in eval_results(cfg, spec):
        result.parent.mkdir(parents=True, exist_ok=True)
        result.write_text("{}")
    assert run_grid(cfg) == {spec.name: "done"}
    record = json.loads((cell / "cell.json").read_text())
    assert (record["status"], record["error"], record["seconds"], record["cell"]["seed"]) == ("done", "", 1234.5, 0)
    assert not (tmp_path / "g" / "logs").exists()  # nothing ran
