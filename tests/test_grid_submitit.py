"""`alfredmat grid --launcher submitit`: cell jobs through submitit's local executor (real processes on a
tiny generated ALFRED) and through a stand-in SLURM (fake sbatch / srun / sacct on PATH)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("submitit")

from alfredmat.grid import GridConfig, run_grid  # noqa: E402
from alfredmat.grid.scheduler import SubmititConfig, cell_status, parse_slurm_options, submit_grid  # noqa: E402

TRAIN = ("--lm", "tiny", "--max-steps", "2", "--batch-size", "2", "--no-progress")
EVAL = ("--limit", "2", "--no-progress")
CELLS = [{"perturb": "none", "alpha": 0, "optimizer": "mat"}, {"perturb": "l,g,s", "alpha": 1, "optimizer": "mat"}]
LOCAL = SubmititConfig(cluster="local", gpus_per_cell=0, cpus_per_cell=1, wait=True, poll_s=0.2)


def _cfg(out: Path, data: tuple[Path, Path], cells: list[dict], train=TRAIN) -> GridConfig:
    return GridConfig(str(out), str(data[1]), str(data[0]), cells, (0,), 1, train, EVAL, show_table=False)


@pytest.fixture(scope="module")
def both_launchers(tiny_alfred, tmp_path_factory) -> tuple[Path, Path, list]:
    """The same 2-cell grid run by `--launcher local` and by `--launcher submitit --cluster local`."""
    base = tmp_path_factory.mktemp("grids")
    assert run_grid(_cfg(base / "local", tiny_alfred, CELLS)) == {"hlsm-s0": "done", "mat-lgs-a1-s0": "done"}
    statuses = submit_grid(_cfg(base / "submitit", tiny_alfred, CELLS), LOCAL, echo=lambda m: None)
    return base / "local", base / "submitit", statuses


def _without(d: dict, *keys: str) -> dict:
    return {k: v for k, v in d.items() if k not in keys}


def test_submitit_cells_equal_local_cells(both_launchers):
    local, sub, statuses = both_launchers
    assert [(s.name, s.state) for s in statuses] == [("hlsm-s0", "finished"), ("mat-lgs-a1-s0", "finished")]
    jobs = json.loads((sub / "grid.json").read_text())["jobs"]
    assert {k: v["state"] for k, v in jobs.items()} == {"hlsm-s0": "finished", "mat-lgs-a1-s0": "finished"}
    assert all(v["job_id"] and v["cluster"] == "local" for v in jobs.values())
    assert json.loads((sub / "status.json").read_text()) == {"hlsm-s0": "finished", "mat-lgs-a1-s0": "finished"}
    for cell in ("hlsm-s0", "mat-lgs-a1-s0"):
        a, b = local / "cells" / cell, sub / "cells" / cell
        steps = [[_without(json.loads(ln), "seconds", "steps_per_s") for ln in (r / "metrics.jsonl").open()]
                 for r in (a, b)]
        assert steps[0] == steps[1] and len(steps[0]) == 2
        for split in ("valid_seen", "valid_unseen"):
            ra, rb = (json.loads((r / "eval" / split / "results.json").read_text()) for r in (a, b))
            assert _without(ra, "config") == _without(rb, "config") and ra["results"]["all"]["success"]["num_evals"] == 2
            assert (a / "eval" / split / "episodes.jsonl").read_bytes() == (b / "eval" / split / "episodes.jsonl").read_bytes()
        # the same chain of commands, up to the (absolute) paths a job is given
        cmds = [(g / "commands" / f"{cell}.sh").read_text().replace(str(g.resolve()), "GRID").replace(str(g), "GRID")
                for g in (local, sub)]
        assert cmds[0] == cmds[1] and cmds[0].count("alfredmat ") == 3


def test_rerun_shows_finished_jobs_and_submits_nothing(both_launchers, tiny_alfred):
    _, sub, _ = both_launchers
    before = json.loads((sub / "grid.json").read_text())["jobs"]
    said: list[str] = []
    statuses = submit_grid(_cfg(sub, tiny_alfred, CELLS), LOCAL, echo=said.append)
    assert [s.state for s in statuses] == ["finished", "finished"] and not any("submitted" in m for m in said)
    after = json.loads((sub / "grid.json").read_text())
    assert {k: v["job_id"] for k, v in after["jobs"].items()} == {k: v["job_id"] for k, v in before.items()}
    assert len(after["invocations"]) == 2 and after["invocations"][-1]["launcher"]["cluster"] == "local"


def _children(pid: int) -> list[int]:
    """Processes whose parent is `pid` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _gone(pid: int, seconds: float = 60) -> None:
    deadline = time.time() + seconds
    while _alive(pid):
        assert time.time() < deadline, f"process {pid} outlived its job"
        time.sleep(0.02)


def _wait_for(path: Path, seconds: float = 300) -> None:
    deadline = time.time() + seconds
    while not path.exists():
        assert time.time() < deadline, f"{path} did not appear"
        time.sleep(0.02)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the job's process through /proc")
def test_preempted_or_killed_cell_continues(both_launchers, tiny_alfred, tmp_path):
    from alfredmat.report import build_report

    out = tmp_path / "g"
    train = ("--lm", "tiny", "--max-steps", "30", "--epochs", "10", "--batch-size", "2", "--no-progress")
    cfg = _cfg(out, tiny_alfred, CELLS[1:], train)
    first = submit_grid(cfg, SubmititConfig(cluster="local", gpus_per_cell=0, cpus_per_cell=1), echo=lambda m: None)
    assert [s.state for s in first] == ["running"]
    run = out / "cells" / "mat-lgs-a1-s0"
    _wait_for(run / "checkpoints" / "last")  # the first checkpoint (the end of epoch 1)
    early = run / "checkpoints" / (run / "checkpoints" / "last").read_text().strip() / "checkpoint.pt"
    # a report of a grid whose cell is still training: the finished cell, and the running one left out
    rep = build_report([both_launchers[0] / "cells" / "hlsm-s0", run])
    assert len(rep.skipped) == 1 and str(run) in rep.skipped[0]
    kept = (early.stat().st_ino, early.stat().st_mtime_ns)
    job_id = first[0].job_id
    (task,) = _children(int(job_id))  # the controller's one task: the job's own Python process
    assert not (run / "checkpoints" / "step_00000030").exists(), "training ended before the signal"
    os.kill(task, signal.SIGUSR2)  # what SLURM sends before a preemption or the time limit
    # requeued by submitit: the same job trains on from that checkpoint; then killed outright mid-training
    later = run / "checkpoints" / "step_00000018" / "checkpoint.pt"
    _wait_for(later)
    (task,) = _children(int(job_id))
    (trainer,) = _children(task)
    os.kill(trainer, signal.SIGSTOP)  # frozen: now only its job's death can end it
    assert not (run / "checkpoints" / "step_00000030").exists(), "training ended before the kill"
    os.kill(task, signal.SIGKILL)
    try:
        _gone(trainer, seconds=30)  # the cell's `train` dies with its job: no orphan writing the cell
    finally:
        if _alive(trainer):
            os.kill(trainer, signal.SIGKILL)
    _gone(int(job_id))  # and the job ends (its controller exits)
    killed = submit_grid(cfg, LOCAL, echo=lambda m: None)  # shows the failed cell, resubmits it, waits
    assert [s.state for s in killed] == ["finished"] and killed[0].job_id != job_id
    assert json.loads((out / "grid.json").read_text())["jobs"]["mat-lgs-a1-s0"]["earlier_jobs"] == [job_id]
    log = (out / "logs" / "mat-lgs-a1-s0.log").read_text()
    trains = [ln for ln in log.splitlines() if ln.startswith("$ alfredmat train")]
    assert len(trains) == 3 and not trains[0].endswith("--resume") and all(t.endswith("--resume") for t in trains[1:])
    assert "preempted" in (out / "submitit" / f"{job_id}_0_log.err").read_text()
    steps = [json.loads(ln)["step"] for ln in (run / "metrics.jsonl").open()]
    assert steps == list(range(1, 31))  # every step once: continued, not restarted
    assert (early.stat().st_ino, early.stat().st_mtime_ns) == kept
    assert (run / "checkpoints" / "last").read_text().strip() == "step_00000030"
    assert (run / "eval" / "valid_unseen" / "results.json").is_file()


FAKE_SLURM = {
    "sbatch": 'n=$(cat "$FAKE/n" 2>/dev/null || echo 4242); echo $((n + 1)) > "$FAKE/n"; '
              'cp "$1" "$FAKE/sbatch-$n.sh"; echo "Submitted batch job $n"',
    "sacct": 'echo "JobID|State|NodeList"; cat "$FAKE/sacct.txt" 2>/dev/null; true',
    "srun": "exit 0",
}


def _fake_slurm(tmp_path: Path) -> dict[str, str]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in FAKE_SLURM.items():
        (bin_dir / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_dir / name).chmod(0o755)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "FAKE": str(tmp_path)}


def test_slurm_submission_states_and_resubmission(tmp_path):
    """Against a stand-in SLURM: the sbatch script carries the options; a rerun reads sacct, shows each
    cell's state (a failed one with its log's last line) and resubmits only the failed cell."""
    from submitit.core.utils import DelayedSubmission

    env = _fake_slurm(tmp_path)
    out = tmp_path / "g"
    args = [sys.executable, "-m", "alfredmat", "grid", "--out", str(out), "--shards", "shards", "--alfred-root",
            "root", "--perturb", "none", "--perturb", "l,g,s", "--alpha", "1,2,3", "--launcher", "submitit",
            "--slurm-partition", "gpu", "--gpus-per-cell", "1", "--cpus-per-cell", "4", "--mem-gb", "16",
            "--timeout-min", "600", "--slurm-array-parallelism", "2", "--slurm-option", "qos=high",
            "--slurm-option", "mail-type=END"]
    first = subprocess.run(args, capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stdout + first.stderr
    script = (tmp_path / "sbatch-4242.sh").read_text()
    for flag in ("--partition=gpu", "--gpus-per-node=1", "--cpus-per-task=4", "--mem=16GB", "--time=600",
                 "--array=0-3%2", "--qos=high", "--mail-type=END", "--signal=USR2@90"):
        assert f"#SBATCH {flag}\n" in script, flag
    assert "submitit.core._submit" in script
    names = ["hlsm-s0", "mat-lgs-a1-s0", "mat-lgs-a2-s0", "mat-lgs-a3-s0"]
    jobs = json.loads((out / "grid.json").read_text())["jobs"]
    assert {k: (v["job_id"], v["state"]) for k, v in jobs.items()} == {n: (f"4242_{i}", "queued")
                                                                       for i, n in enumerate(names)}
    # the scheduler moves on: one cell evaluated, one running, one pending, one failed
    for split in ("valid_seen", "valid_unseen"):
        (out / "cells" / names[0] / "eval" / split).mkdir(parents=True)
        (out / "cells" / names[0] / "eval" / split / "results.json").write_text("{}")
    (tmp_path / "sacct.txt").write_text("4242_0|COMPLETED|n1\n4242_1|RUNNING|n2\n4242_2|PENDING|\n4242_3|FAILED|n3\n")
    (out / "logs").mkdir()
    (out / "logs" / f"{names[3]}.log").write_text("$ alfredmat train ...\ntorch.OutOfMemoryError: CUDA out of memory\n")
    second = subprocess.run(args, capture_output=True, text=True, env=env)
    assert second.returncode == 0, second.stdout + second.stderr
    assert "resubmitting mat-lgs-a3-s0 (failed: FAILED: torch.OutOfMemoryError: CUDA out of memory)" in second.stdout
    lines = second.stdout.splitlines()
    assert "hlsm-s0  finished  job 4242_0" in lines and "mat-lgs-a1-s0  running  job 4242_1" in lines
    assert "mat-lgs-a2-s0  queued  job 4242_2" in lines and "mat-lgs-a3-s0  queued  job 4243" in lines
    assert sorted(p.name for p in tmp_path.glob("sbatch-*.sh")) == ["sbatch-4242.sh", "sbatch-4243.sh"]
    resubmitted = DelayedSubmission.load(out / "submitit" / "4243_submitted.pkl").function
    assert resubmitted.spec.name == "mat-lgs-a3-s0" and resubmitted.cfg.out == str(out.resolve())
    jobs = json.loads((out / "grid.json").read_text())["jobs"]
    assert jobs[names[3]]["job_id"] == "4243" and jobs[names[3]]["earlier_jobs"] == ["4242_3"]
    assert json.loads((out / "status.json").read_text()) == dict(zip(names, ["finished", "running", "queued",
                                                                              "queued"]))


def test_bad_options_are_one_line_errors(tmp_path):
    base = [sys.executable, "-m", "alfredmat", "grid", "--out", str(tmp_path / "g"), "--shards", "s",
            "--alfred-root", "r", "--perturb", "none"]
    env = {k: v for k, v in os.environ.items()}
    env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep) if not (Path(p) / "srun").exists())
    for extra, why in ((["--cluster", "local"], "--cluster is an option of --launcher submitit"),
                       (["--launcher", "submitit", "--jobs", "2"], "--jobs is an option of --launcher local"),
                       (["--launcher", "submitit", "--slurm-option", "qos"], "expected KEY=VALUE"),
                       (["--launcher", "submitit", "--cluster", "slurm"], "no `sbatch`|Could not detect \"srun\"")):
        r = subprocess.run(base + extra, capture_output=True, text=True, env=env)
        assert r.returncode != 0 and any(w in r.stderr for w in why.split("|")), (extra, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, (extra, r.stderr)


def test_executor_parameters_and_unknown_jobs():
    scfg = SubmititConfig(partition="gpu", slurm_options=parse_slurm_options(["qos=high", "--nodelist=n[1-2]",
                                                                              "exclusive=user", "gres=gpu:2"]))
    p = scfg.parameters()
    assert p["slurm_partition"] == "gpu" and p["slurm_qos"] == "high" and p["slurm_nodelist"] == "n[1-2]"
    assert p["slurm_exclusive"] == "user" and p["slurm_gres"] == "gpu:2" and "slurm_additional_parameters" not in p
    assert p["gpus_per_node"] == 1 and p["timeout_min"] == 1440
    p = SubmititConfig(slurm_options=(("reservation", "r1"),)).parameters()
    assert p["slurm_additional_parameters"] == {"reservation": "r1"}
    with pytest.raises(ValueError, match="cluster"):
        SubmititConfig(cluster="pbs")
    with pytest.raises(ValueError, match="timeout-min"):
        SubmititConfig(timeout_min=0)
    # a job the scheduler does not list: queued just after sbatch, unknown later
    from alfredmat.condition import Condition
    from alfredmat.grid import CellSpec

    cfg = GridConfig("/nonexistent-grid", "s", "r", CELLS, (0,))
    rec = {"job_id": "77", "cluster": "slurm", "folder": "/nonexistent-grid/submitit", "submitted_at": 1000.0}
    spec = CellSpec(Condition("none", 0, "mat"), 0)
    assert cell_status(cfg, spec, rec, {}, now=1010.0).state == "queued"
    assert cell_status(cfg, spec, rec, {}, now=5000.0).state == "unknown"  # not resubmitted: it may still run
    assert cell_status(cfg, spec, rec, {"77": "CANCELLED"}, now=5000.0).state == "failed"
    assert cell_status(cfg, spec, None, {}).state == "missing"
