"""`alfredmat bench gpu`: the CUDA path (`--device cuda`, bf16 autocast, fused CUDA Adam, nccl) run for real once.

    alfredmat bench gpu --out docs/results/gpu/summary.json     # on a machine with a GPU, ~8 minutes
    alfredmat bench gpu --dry-run --out /tmp/plan.json           # anywhere, seconds: plan and validate only

Written because no GPU was available while the CUDA code was written: a researcher's first paper-scale run
should not be where an untested path fails. Five steps, each with a time budget: (1) unpack and preprocess
valid_seen, (2) train 300 MAT steps on CUDA (bf16) with a BERT-base-sized random LM and with `--lm minilm`,
and the MiniLM run's first 30 steps on CPU in fp32, (3) evaluate the CUDA checkpoint on 100 valid_unseen
episodes on CUDA and on CPU, (4) time clean / MAT fused / MAT naive steps on CUDA, (5) a 2-process torchrun
(nccl; skipped with a message on one GPU). The steps run the real `alfredmat` commands as subprocesses, so
the check exercises what a user runs. The dry run parses every planned command with the CLI's own parser
(a renamed option fails it), binds every planned library call to its signature and checks the inputs, and
writes the same JSON shape with `"dry_run": true` and every check's `pass` null.

This module runs the check and writes its summary; the plan and its thresholds are in `gpu_plan`, the library
calls in `gpu_calls`, the dry run's validation in `gpu_validate`, the checks in `gpu_checks`.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

from alfredmat.bench.config import GpuCheckConfig
from alfredmat.bench.gpu_calls import CALLS
from alfredmat.bench.gpu_checks import evaluate_checks, read_metrics
from alfredmat.bench.gpu_plan import (
    COMPARE_STEPS,
    KL_MIN,
    LOSS_TOL_MAX,
    LOSS_TOL_MEAN,
    PAPER_CELL_STEPS,
    RATIO_RANGE,
    Action,
    Step,
    plan,
)
from alfredmat.bench.gpu_validate import validate
from alfredmat.util.log import get_logger

log = get_logger(__name__)


def run_action(a: Action, timeout: float) -> None:
    """Run one action, its output to its log; records rc, seconds and the last error line."""
    start = time.perf_counter()
    try:
        if a.argv:
            Path(a.log).parent.mkdir(parents=True, exist_ok=True)
            with open(a.log, "w") as log:
                a.rc = subprocess.run(a.argv, stdout=log, stderr=subprocess.STDOUT, timeout=max(timeout, 1),
                                      check=False).returncode
            if a.rc:
                tail = [ln for ln in Path(a.log).read_text().splitlines() if ln.strip()][-1:]
                a.error = tail[0] if tail else f"exit {a.rc}"
        else:
            a.result, a.rc = CALLS[a.call](**a.kwargs), 0
    except subprocess.TimeoutExpired:
        a.rc, a.error = 124, f"killed after {timeout:.0f} s (the step's budget)"
    except Exception as e:  # noqa: BLE001 - the check records any failure and goes on
        a.rc, a.error = 1, f"{type(e).__name__}: {e}"
    a.seconds = round(time.perf_counter() - start, 2)


def run_step(step: Step, work: Path) -> None:
    """Run a step's actions in order (stop at the first failure), then evaluate its checks."""
    if step.skip:
        step.status = "skipped"
        log.info(f"{step.name}: {step.skip}")
        return
    start = time.perf_counter()
    for a in step.actions:
        run_action(a, step.budget_s * 1.5 - (time.perf_counter() - start))  # over budget fails; half more to finish
        if a.rc:
            break
    step.seconds = round(time.perf_counter() - start, 2)
    evaluate_checks(step, work)
    step.status = "ok" if all(c.pass_ for c in step.checks) else "failed"
    log.info(f"{step.name}: {step.status} in {step.seconds} s")


def timings(steps: list[Step]) -> dict:
    """Step times (ms) from the bench and from the 300-step runs, and the projected paper-scale cell."""
    out: dict[str, Any] = {"step_seconds": {s.name: s.seconds for s in steps}}
    bench = next(s for s in steps if s.name == "4_bench").actions[0].result
    if bench:
        out["bench"] = bench
    for s in steps:
        for c in s.checks:
            if c.name == "mat_diagnostics_bf16" and "per_run" in c.detail:
                for run in c.detail["runs"]:
                    secs = [r["seconds"] for r in read_metrics(run)[10:]]  # after warm-up
                    if secs:
                        med = statistics.median(secs)
                        out[f"train_step_s_{Path(run).name}"] = round(med, 4)
                        out[f"projected_paper_cell_h_{Path(run).name}"] = round(med * PAPER_CELL_STEPS / 3600, 2)
    return out


def _environment() -> dict:
    """The device, versions and commit the summary is about."""
    import torch

    from alfredmat.util.provenance import record

    cuda = torch.cuda.is_available()
    rec = record()
    return {"device": torch.cuda.get_device_name(0) if cuda else None, "cuda_available": cuda,
            "gpus": torch.cuda.device_count() if cuda else 0, "torch_cuda": torch.version.cuda,
            **{k: rec[k] for k in ("git_commit", "torch", "transformers", "python")}}


class NoCudaError(RuntimeError):
    """A real run was asked for on a machine without a CUDA device."""


def run(cfg: GpuCheckConfig, app: Any) -> dict:
    """Plan, validate (planned commands by the CLI's typer `app`), and (unless dry) run the five steps; writes and
    returns the JSON summary."""
    env = _environment()
    if not cfg.dry_run and not env["cuda_available"]:
        raise NoCudaError("no CUDA device here (torch.cuda.is_available() is False); run it on a GPU machine, "
                          "or pass --dry-run to plan and validate only")
    work, alfred_src = Path(cfg.work).resolve(), Path(cfg.alfred_src).resolve()
    steps = plan(work, alfred_src, env["gpus"], cfg.workers)
    errors = validate(steps, work, alfred_src, app)
    started = time.perf_counter()
    if not cfg.dry_run and not errors:
        for step in steps:
            run_step(step, work)
    summary = {"dry_run": cfg.dry_run, **env, "work": str(work), "alfred_src": str(alfred_src),
               "total_budget_s": sum(s.budget_s for s in steps), "validation_errors": errors,
               "tolerances": {"loss_tol_mean": LOSS_TOL_MEAN, "loss_tol_max": LOSS_TOL_MAX,
                              "compare_steps": COMPARE_STEPS, "ratio_range": list(RATIO_RANGE), "kl_min": KL_MIN},
               "steps": [{"name": s.name, "budget_s": s.budget_s, "status": s.status, "skip": s.skip,
                          "seconds": s.seconds, "actions": [a.describe() for a in s.actions],
                          "checks": [{"name": c.name, "description": c.description, "pass": c.pass_,
                                      "detail": c.detail} for c in s.checks]} for s in steps],
               "timings": {} if cfg.dry_run or errors else timings(steps),
               "seconds": round(time.perf_counter() - started, 2)}
    ran = [c["pass"] for s in summary["steps"] if s["status"] != "skipped" for c in s["checks"]]
    summary["passed"] = None if cfg.dry_run else (not errors and all(ran))
    Path(cfg.out).parent.mkdir(parents=True, exist_ok=True)
    Path(cfg.out).write_text(json.dumps(summary, indent=2) + "\n")
    return summary
