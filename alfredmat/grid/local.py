"""`alfredmat grid`: train + evaluate every cell of an ablation grid, resumably and in parallel.

    alfredmat grid --out runs/t3 --preset paper-table3 --seeds 0,1,2 --shards shards --alfred-root ~/alfred

A cell is one (perturbation set, α, optimiser, seed). Its directory is an ordinary run directory
(`alfredmat train --out`), evaluated on valid_seen and valid_unseen (`alfredmat eval --run`), so
`alfredmat report GRID/cells/*` reads it like any run. Each cell is a chain of separate
`alfredmat` processes whose command lines are printed (and saved in GRID/commands/<cell>.sh, their
output in GRID/logs/<cell>.log). Here the cells run in local processes, `--jobs` at a time;
`alfredmat.grid.scheduler` (`--launcher submitit`) runs the same `run_cell` as one scheduler job per cell. A
finished cell is skipped on a rerun, a half-trained one resumes from its checkpoint (`train --resume`),
and a failing cell is recorded in its `cell.json` while the others go on. A SIGTERM or Ctrl-C is passed on
to the running commands (`util/interrupt.py`): a training command saves the step it is on and ends, the cell
is recorded as stopped, no further command starts, and a rerun continues where it stopped.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

from alfredmat.grid.cells import (
    GRID_FILE,
    CellSpec,
    GridConfig,
    cell_commands,
    cell_dir,
    cell_state,
    eval_results,
    read_cell_record,
    read_grid_record,
    update_grid_status,
    write_cell_record,
)
from alfredmat.grid.table import LiveTable
from alfredmat.util.interrupt import StopRequest
from alfredmat.util.io import atomic_write_text
from alfredmat.util.provenance import record as provenance


class Commands:
    """The cells' running commands, so that a stop request reaches each of them exactly once (a second
    signal would make a training command end without saving its step)."""

    def __init__(self, stop: StopRequest) -> None:
        self._stop, self._lock, self._live, self._told = stop, threading.Lock(), set(), set()

    def run(self, argv: list[str], **popen: Any) -> int:
        """Run a command to its end and return its exit status."""
        with subprocess.Popen(argv, **popen) as process:
            with self._lock:
                self._live.add(process)
                if self._stop.signal is not None:  # the request came as the command started
                    self._tell(process, self._stop.signal)
            try:
                return process.wait()
            except BaseException:  # this process is ending (a submitit job requeued): the command ends with it
                process.kill()
                raise
            finally:
                with self._lock:
                    self._live.discard(process)
                    self._told.discard(process)

    def send(self, signum: int) -> None:
        """Pass a signal on to every running command (called from the main thread's signal handler)."""
        with self._lock:
            for process in self._live:
                self._tell(process, signum)

    def _tell(self, process: subprocess.Popen, signum: int) -> None:
        if process not in self._told:  # the process itself, not its pid, which the system may reuse
            self._told.add(process)
            process.send_signal(signum)


def run_cell(cfg: GridConfig, spec: CellSpec, states: dict[str, str],
             preexec: Callable[[], None] | None = None, stop: StopRequest | None = None,
             commands: Commands | None = None) -> str:
    """Run one cell's chain of commands; returns the final status (done, failed, stopped). `preexec` runs in
    each command's process before it starts (the submitit launcher keeps the preemption signal away from the
    commands and ties their lives to the job's); `stop` ends the chain at a stop request."""
    stop = stop or StopRequest()
    commands = commands or Commands(stop)
    run = cell_dir(cfg.out, spec)
    prior = cell_state(cfg, spec)
    record = read_cell_record(run)
    if prior == "done":
        if record.get("status") != "done":  # its evaluations were finished outside the grid: say it is done
            write_cell_record(run, "done", "", record.get("seconds", 0.0), spec)
        states[spec.name] = "done (kept)"
        return "done"
    if stop.signal is not None:  # the grid is stopping: a cell not begun stays as it is
        return prior
    resume = (run / "checkpoints" / "last").is_file()
    trained = record.get("status") == "done"  # its chain finished once: the training is complete
    if not resume and not trained and run.exists():
        shutil.rmtree(run)  # killed before its first checkpoint: nothing to keep, start the cell afresh
    cmds = cell_commands(cfg, spec, resume=resume)
    # a cell finished before (say, under fewer perception profiles) is not retrained; finished evaluations stay
    todo = [not trained] + [not r.exists() for r in eval_results(cfg, spec)]
    # the cell's seconds so far (training, evaluations, a stopped or failed try): cell.json's figure stays the total
    before = record.get("seconds", 0.0) if run.exists() else 0.0
    run.mkdir(parents=True, exist_ok=True)
    grid_dir = Path(cfg.out)
    atomic_write_text(grid_dir / "commands" / f"{spec.name}.sh", "\n".join(shlex.join(c) for c in cmds) + "\n")
    log = grid_dir / "logs" / f"{spec.name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    for i, cmd in enumerate(cmds):
        if not todo[i]:
            continue
        if stop.signal is not None:
            return _stopped(run, spec, states, stop, "before it started", before + time.time() - t0)
        states[spec.name] = ("training" if i == 0 else f"eval {_eval_label(cmd)}")
        with log.open("a") as fh:
            fh.write(f"$ {shlex.join(cmd)}\n")
            fh.flush()
            rc = commands.run([sys.executable, "-m", "alfredmat", *cmd[1:]], stdout=fh, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, env=child_env(cfg.jobs), preexec_fn=preexec)
        if rc != 0 and stop.signal is not None:
            return _stopped(run, spec, states, stop, f"during `{shlex.join(cmd)}`", before + time.time() - t0)
        if rc != 0:
            write_cell_record(run, "failed", f"`{shlex.join(cmd)}` exited {rc}; see {log}", before + time.time() - t0, spec)
            states[spec.name] = "failed"
            return "failed"
    write_cell_record(run, "done", "", before + time.time() - t0, spec)
    states[spec.name] = "done"
    return "done"


def _stopped(run: Path, spec: CellSpec, states: dict[str, str], stop: StopRequest, when: str,
             seconds: float) -> str:
    """Record a cell ended by a stop request (a rerun continues it) and return its state."""
    write_cell_record(run, "stopped", f"stopped by {stop.name} {when}; rerun the grid to continue", seconds, spec)
    states[spec.name] = "stopped"
    return "stopped"


def _eval_label(cmd: list[str]) -> str:
    split = "valid_" + cmd[cmd.index("--split") + 1]
    split += f" ({cmd[cmd.index('--perception') + 1]})" if "--perception" in cmd else ""
    split += f" (language {cmd[cmd.index('--language') + 1]})" if "--language" in cmd else ""
    return split + (" subgoals" if "--subgoals" in cmd else "")


def child_env(jobs: int, environ: dict[str, str] | None = None, cores: int | None = None) -> dict[str, str]:
    """The environment of a cell's commands: the cores shared out between the parallel cells.

    Two cells with two threads each on two cores run slower together than one after the other
    (measured: 100 MAT steps 0.53 s/step alone, 0.69 s/step each as two one-thread jobs, so 1.5x
    the throughput); a user's own OMP_NUM_THREADS wins.
    """
    env = dict(os.environ if environ is None else environ)
    if jobs > 1 and "OMP_NUM_THREADS" not in env:
        env["OMP_NUM_THREADS"] = str(max(1, (cores or os.cpu_count() or 1) // jobs))
    return env


# --- the grid ------------------------------------------------------------------------------------
def run_grid(cfg: GridConfig, stop: StopRequest | None = None) -> dict[str, str]:
    """Run every cell (up to `jobs` at once); returns cell name → final status. A `stop` request (from
    `util.interrupt.stop_requests`) is passed on to the running commands and ends the grid."""
    specs = cfg.specs()
    out = Path(cfg.out)
    for spec in specs:
        resume = (cell_dir(out, spec) / "checkpoints" / "last").is_file()
        for cmd in cell_commands(cfg, spec, resume):
            print(shlex.join(cmd), flush=True)
    if cfg.dry_run:  # writes nothing
        return {s.name: cell_state(cfg, s) for s in specs}
    out.mkdir(parents=True, exist_ok=True)
    record_invocation(out, cfg, specs)
    states = {s.name: cell_state(cfg, s) for s in specs}
    stop = stop or StopRequest()
    commands = Commands(stop)
    stop.listeners.append(commands.send)
    with LiveTable(states, cfg.show_table), ThreadPoolExecutor(max_workers=cfg.jobs) as pool:
        results = dict(zip([s.name for s in specs],
                           pool.map(lambda s: run_cell(cfg, s, states, stop=stop, commands=commands), specs)))
    update_grid_status(out, results)
    return results


def record_invocation(out: Path, cfg: GridConfig, specs: list[CellSpec], launcher: dict | None = None) -> None:
    """grid.json: every invocation's config (and launcher options), and the union of their cells (two
    presets may share a grid directory, and so their common cells, such as the baseline); other keys
    (the submitit launcher's "jobs") are kept."""
    path = out / GRID_FILE
    prior = read_grid_record(out)
    runs = prior.pop("invocations", [prior.pop("config")] if "config" in prior else [])
    cells = list(dict.fromkeys([*prior.pop("cells", []), *(s.name for s in specs)]))
    this = {**asdict(cfg), **({"launcher": launcher} if launcher else {}), "record": provenance()}
    atomic_write_text(path, json.dumps({"invocations": [*runs, this], "cells": cells, **prior},
                                       indent=1, default=list) + "\n")
