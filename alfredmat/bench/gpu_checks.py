"""`alfredmat bench gpu`'s checks, evaluated on what a step's run left: the loss curves of CUDA and CPU, MAT's
diagnostics under bf16, the CPU evaluation of the CUDA checkpoint, the timings, the torchrun run."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

from alfredmat.bench.gpu_plan import (
    COMPARE_STEPS,
    EVAL_EPISODES,
    KL_MIN,
    LOSS_TOL_MAX,
    LOSS_TOL_MEAN,
    RATIO_RANGE,
    TORCHRUN_STEPS,
    Step,
)
from alfredmat.evaluate.records import RunDir


def read_metrics(run: str | Path) -> list[dict]:
    """A run's metrics.jsonl as a list of per-step records."""
    return [json.loads(line) for line in (Path(run) / "metrics.jsonl").read_text().splitlines() if line.strip()]


def curves_agree(cuda: list[float], cpu: list[float], tol_mean: float = LOSS_TOL_MEAN,
                 tol_max: float = LOSS_TOL_MAX) -> tuple[bool, dict]:
    """Per-step relative |Δ| of two loss curves of the same length; pass if mean and max are within tolerance."""
    if len(cuda) != len(cpu) or not cuda:
        return False, {"reason": f"curves of {len(cuda)} and {len(cpu)} steps"}
    rel = [abs(a - b) / max(abs(b), 1e-12) for a, b in zip(cuda, cpu)]
    ok = all(math.isfinite(r) for r in rel) and statistics.mean(rel) <= tol_mean and max(rel) <= tol_max
    return ok, {"mean_rel": round(statistics.mean(rel), 5), "max_rel": round(max(rel), 5), "steps": len(rel)}


def mat_nontrivial(records: list[dict]) -> tuple[bool, dict]:
    """The MAT issue's thresholds on one run's per-step diagnostics."""
    if not records:
        return False, {"reason": "no steps"}
    lo, hi = RATIO_RANGE
    ratios = [r[f"delta_ratio_{m}"] for r in records for m in "lgs"]
    kl = statistics.mean(r["kl"] for r in records)
    gain = statistics.mean(r["adv_gain"] for r in records)
    finite = all(math.isfinite(v) for r in records for v in r.values() if isinstance(v, float))
    ok = finite and all(lo < x < hi for x in ratios) and kl >= KL_MIN and gain > 0
    return ok, {"ratio_min": min(ratios), "ratio_max": max(ratios), "kl_mean": kl, "adv_gain_mean": gain,
                "finite": finite, "steps": len(records)}


def evaluate_checks(step: Step, work: Path) -> None:
    """Set `pass_` (and `detail`) of each check of a step that has run."""
    from alfredmat.train.config import read_config_file

    for c in step.checks:
        try:
            if c.name == "no_error":
                c.pass_ = all(a.rc == 0 for a in step.actions)
            elif c.name == "within_budget":
                c.pass_ = step.seconds is not None and step.seconds <= step.budget_s
            elif c.name == "bf16_on_cuda":
                cfgs = [read_config_file(Path(r) / "config.toml") for r in c.detail["runs"]]
                c.pass_ = all(x["device"] == "cuda" and x["bf16"] for x in cfgs)
            elif c.name == "loss_curves_agree":
                cuda = [r["loss"] for r in read_metrics(c.detail["cuda"])[:COMPARE_STEPS]]
                cpu = [r["loss"] for r in read_metrics(c.detail["cpu"])[:COMPARE_STEPS]]
                c.pass_, d = curves_agree(cuda, cpu)
                c.detail.update(d)
            elif c.name == "mat_diagnostics_bf16":
                results = {r: mat_nontrivial(read_metrics(r)) for r in c.detail["runs"]}
                c.pass_ = all(ok for ok, _ in results.values())
                c.detail["per_run"] = {r: d for r, (_, d) in results.items()}
                c.detail["cpu_fp32"] = mat_nontrivial(read_metrics(c.detail["cpu_fp32_reference"]))[1]  # for comparison
            elif c.name == "evaluates_on_cpu":
                res = RunDir(Path(c.detail["results"]).parent).results()  # the evaluation's one reader
                n = res["results"]["all"]["success"]["num_evals"]
                c.detail.update({"episodes": n, "errors": len(res.get("errors", []))})
                c.pass_ = n == EVAL_EPISODES and not res.get("errors")
            elif c.name == "timings_recorded":
                r = step.actions[0].result or {}
                c.pass_ = all(r.get(k, 0) > 0 for k in ("clean_ms", "mat_fused_ms", "mat_naive_ms"))
            elif c.name == "ddp_trains":
                recs = read_metrics(c.detail["run"])
                c.pass_ = len(recs) == TORCHRUN_STEPS and all(math.isfinite(r["loss"]) for r in recs)
        except (OSError, KeyError, ValueError, TypeError) as e:
            c.pass_, c.detail["error"] = False, f"{type(e).__name__}: {e}"
