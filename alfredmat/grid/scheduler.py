"""`alfredmat grid --launcher submitit`: one scheduler job per grid cell, through submitit.

At paper scale a cell is ~126k GPU steps and a Table 3 grid with 3 seeds ~20 GPU-days: that runs on a
SLURM cluster, not on one machine. Each cell becomes one job that runs exactly what `--launcher local`
runs (`grid.run_cell`: train, then eval on both folds). When SLURM preempts the job or its time limit
nears, submitit signals it and calls `CellJob.checkpoint`, which requeues the same callable; on restart
`run_cell` continues the cell from its own training checkpoint (`train --resume`) and its evaluations
from their episodes.jsonl, so a preempted cell continues instead of restarting. `--cluster local` runs
the same jobs as local processes (submitit's LocalExecutor), which is how this is tested.

GRID/grid.json["jobs"] records each cell's job (id, cluster, state, the log's last line) and
GRID/status.json each cell's state; a rerun asks the scheduler about the recorded jobs and submits only
the cells that are missing or failed.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import submitit
from submitit.core.job_environment import JobEnvironment
from submitit.core.utils import DelayedSubmission, JobPaths

from alfredmat.grid.cells import (
    GRID_FILE,
    CellSpec,
    GridConfig,
    cell_commands,
    cell_dir,
    cell_state,
    read_grid_record,
    update_grid_status,
)
from alfredmat.grid.config import SubmititConfig, parse_slurm_options  # noqa: F401 (defined there, torch-free)
from alfredmat.grid.local import record_invocation, run_cell
from alfredmat.grid.table import LiveTable
from alfredmat.util.io import atomic_write_text
from alfredmat.util.log import get_logger

log = get_logger(__name__)
NO_SBATCH = ("no `sbatch` on this machine's PATH: a SLURM submission cannot work here (submit from the "
             "cluster's login node, or use --cluster local)")

MAX_TIMEOUTS = 20  # time-limit requeues per cell: enough for a 126k-step cell in 24 h slices
UNKNOWN_GRACE_S = 600  # sacct may not list a job for a while after sbatch; past that it is shown as unknown
_QUEUED = {"PENDING", "REQUEUED", "REQUEUE_FED", "REQUEUE_HOLD", "CONFIGURING", "SUSPENDED", "RESIZING"}
_RUNNING = {"RUNNING", "COMPLETING", "STAGE_OUT", "SIGNALING"}


class CellJob(submitit.helpers.Checkpointable):
    """One cell as a submitit job: `run_cell`, i.e. train (or resume) then evaluate both folds."""

    def __init__(self, cfg: GridConfig, spec: CellSpec) -> None:
        self.cfg, self.spec = cfg, spec

    def __call__(self) -> str:
        return run_cell(self.cfg, self.spec, {}, preexec=_child_setup)

    def checkpoint(self) -> DelayedSubmission:
        """Requeue the same callable: its state is on disk (the training checkpoint, episodes.jsonl),
        and `run_cell` picks it up, so nothing needs to be carried in the pickle."""
        return DelayedSubmission(CellJob(self.cfg, self.spec))


def _child_setup() -> None:
    """In each of the cell's commands, before it starts. SLURM signals every process of the job step,
    and a `train` killed by the signal would read as a failed cell: ignore it, the job's own handler
    checkpoints, requeues and ends the command. And the command dies with its job (Linux): a job killed
    outright must not leave a `train` behind that writes the cell while its resubmitted twin does."""
    signal.signal(JobEnvironment._usr_sig(), signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


# --- states --------------------------------------------------------------------------------------
@dataclass
class CellStatus:
    """A cell's state as `alfredmat grid` shows it."""

    name: str
    state: str  # missing | queued | running | finished | failed | unknown (not listed by the scheduler)
    job_id: str = ""
    detail: str = ""  # for a failed cell: the last line of its log


def _last_line(*paths: Path) -> str:
    """The last non-empty line of the first of `paths` that has one."""
    for p in paths:
        if p.is_file():
            lines = [ln.strip() for ln in p.read_text(errors="replace").splitlines() if ln.strip()]
            if lines:
                return lines[-1][:300]
    return ""


def _local_alive(pid: str) -> bool:
    """Whether a LocalExecutor job (its controller process, whose pid is the job id) still runs."""
    proc = Path("/proc") / pid
    if not Path("/proc/self").exists():  # no procfs: fall back on the signal-0 probe
        try:
            os.kill(int(pid), 0)
        except (OSError, ValueError):
            return False
        return True
    try:
        stat = (proc / "stat").read_text()
        cmdline = (proc / "cmdline").read_bytes()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] != "Z" and b"submitit" in cmdline


def _scheduler_states(jobs: dict[str, dict]) -> dict[str, str]:
    """job id → the scheduler's state: one sacct call for every SLURM job, /proc for local ones."""
    out: dict[str, str] = {}
    slurm = {rec["job_id"]: submitit.SlurmJob(rec["folder"], rec["job_id"])
             for rec in jobs.values() if rec["cluster"] == "slurm"}
    for jid, job in slurm.items():
        out[jid] = job.state.split(" ")[0]  # "CANCELLED by 123" → CANCELLED
    for rec in jobs.values():
        if rec["cluster"] == "local":
            out[rec["job_id"]] = "RUNNING" if _local_alive(rec["job_id"]) else "ENDED"
    return out


def cell_status(cfg: GridConfig, spec: CellSpec, rec: dict | None, scheduler: dict[str, str],
                now: float | None = None) -> CellStatus:
    """Finished (both evaluations written), else what the cell's recorded job says."""
    name = spec.name
    log = Path(cfg.out) / "logs" / f"{name}.log"
    local = cell_state(cfg, spec)
    if local == "done":
        return CellStatus(name, "finished", rec["job_id"] if rec else "")
    if rec is None:
        return CellStatus(name, "failed", "", _last_line(log)) if local in ("failed", "stopped") else CellStatus(name, "missing")
    jid = rec["job_id"]
    paths = JobPaths(rec["folder"], jid, 0)
    failed = CellStatus(name, "failed", jid, _last_line(log, paths.stderr) or "the job ended without a log")
    if paths.result_pickle.is_file():  # the job has ended; a finished cell was caught above
        return failed
    state = scheduler.get(jid, "UNKNOWN")
    if state in _QUEUED:
        return CellStatus(name, "queued", jid)
    if state in _RUNNING:
        return CellStatus(name, "running", jid)
    if state in ("UNKNOWN", "READY"):
        if (now or time.time()) - rec.get("submitted_at", 0) < UNKNOWN_GRACE_S:
            return CellStatus(name, "queued", jid)  # just submitted: not in sacct yet
        # not resubmitted: a job that may still run must not get a twin writing the same cell
        return CellStatus(name, "unknown", jid, f"the scheduler does not list job {jid}; delete the cell's entry "
                                                f"from grid.json's \"jobs\" to resubmit it")
    if state not in ("ENDED", "COMPLETED"):
        failed.detail = f"{state}: {failed.detail}"
    return failed


def grid_status(cfg: GridConfig, specs: list[CellSpec], jobs: dict[str, dict]) -> list[CellStatus]:
    """Every cell's state, asking the scheduler about the recorded jobs once."""
    scheduler = _scheduler_states({k: v for k, v in jobs.items() if k in {s.name for s in specs}})
    return [cell_status(cfg, s, jobs.get(s.name), scheduler) for s in specs]


# --- submitting ----------------------------------------------------------------------------------
def _absolute(cfg: GridConfig) -> GridConfig:
    """Jobs may start in another directory (a SLURM node, `--slurm-option chdir=...`): absolute paths."""
    return replace(cfg, out=str(Path(cfg.out).resolve()), shards=str(Path(cfg.shards).resolve()),
                   alfred_root=str(Path(cfg.alfred_root).resolve()), show_table=False)


def make_executor(folder: Path, scfg: SubmititConfig) -> submitit.AutoExecutor:
    """submitit's executor for `scfg.cluster`, with the cell jobs' resources."""
    ex = submitit.AutoExecutor(folder=folder, cluster=scfg.cluster, slurm_max_num_timeout=MAX_TIMEOUTS,
                               local_max_num_timeout=MAX_TIMEOUTS)
    params = scfg.parameters()
    if scfg.cluster == "local":
        params = {k: v for k, v in params.items() if not k.startswith("slurm_")}
    ex.update_parameters(**params)
    return ex


def _read_jobs(out: Path) -> dict[str, dict]:
    return dict(read_grid_record(out).get("jobs", {}))


def _write_jobs(out: Path, jobs: dict[str, dict], statuses: list[CellStatus]) -> None:
    """grid.json["jobs"] (each cell's job and state) and status.json (cell → state), atomically."""
    for st in statuses:
        if st.name in jobs:
            jobs[st.name].update(state=st.state, detail=st.detail)
    record = read_grid_record(out)
    atomic_write_text(out / GRID_FILE, json.dumps({**record, "jobs": jobs}, indent=1) + "\n")
    update_grid_status(out, {s.name: s.state for s in statuses})


def submit_grid(cfg: GridConfig, scfg: SubmititConfig, echo=print) -> list[CellStatus]:
    """Show the state of every cell, submit one job per missing or failed cell (none with `dry_run`),
    and with `scfg.wait` block until every job has ended; returns the cells' states."""
    cfg = _absolute(cfg)
    specs = cfg.specs()
    out = Path(cfg.out)
    jobs = _read_jobs(out)
    before = grid_status(cfg, specs, jobs)
    todo = [s for s, st in zip(specs, before) if st.state in ("missing", "failed")]
    no_sbatch = scfg.cluster == "slurm" and shutil.which("sbatch") is None
    if cfg.dry_run:  # writes nothing
        for spec in specs:
            resume = (cell_dir(out, spec) / "checkpoints" / "last").is_file()
            for cmd in cell_commands(cfg, spec, resume):
                echo(shlex.join(cmd))
        if no_sbatch:
            log.warning(f"alfredmat grid: {NO_SBATCH}")
        return before
    if no_sbatch and todo:
        raise RuntimeError(NO_SBATCH)
    out.mkdir(parents=True, exist_ok=True)
    record_invocation(out, cfg, specs, launcher={"launcher": "submitit", **asdict(scfg)})
    submitted = []
    if todo:
        for spec, st in zip(specs, before):
            if st.state == "failed":
                echo(f"resubmitting {spec.name} (failed: {st.detail or 'no log'})")
        ex = make_executor(out / "submitit", scfg)
        submitted = ex.submit_array([CellJob(cfg, s) for s in todo])
        for spec, job in zip(todo, submitted):
            prior = jobs.get(spec.name, {})
            earlier = [*prior.get("earlier_jobs", []), *([prior["job_id"]] if prior else [])]
            jobs[spec.name] = {"job_id": str(job.job_id), "cluster": scfg.cluster, "folder": str(out / "submitit"),
                               "submitted_at": round(time.time(), 1), "earlier_jobs": earlier}
            echo(f"submitted {spec.name}: job {job.job_id}")
    statuses = grid_status(cfg, specs, jobs)
    _write_jobs(out, jobs, statuses)
    if scfg.wait:
        statuses = _wait(cfg, specs, jobs, submitted, scfg)
    return statuses


def _wait(cfg: GridConfig, specs: list[CellSpec], jobs: dict[str, dict], submitted: list,
          scfg: SubmititConfig) -> list[CellStatus]:
    """Poll until no cell is queued or running (a live table on a terminal)."""
    statuses = grid_status(cfg, specs, jobs)
    view = {s.name: s.state for s in statuses}
    with LiveTable(view, sys.stderr.isatty()):
        while any(s.state in ("queued", "running") for s in statuses):
            time.sleep(scfg.poll_s or (1.0 if scfg.cluster == "local" else 60.0))
            for job in submitted:
                job.done()  # reaps a finished local controller, so that it does not linger as a zombie
            statuses = grid_status(cfg, specs, jobs)
            view.update({s.name: f"{s.state} {s.job_id}".strip() for s in statuses})
    _write_jobs(Path(cfg.out), jobs, statuses)
    return statuses
