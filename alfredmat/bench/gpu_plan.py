"""`alfredmat bench gpu`'s plan: the five steps (their commands, library calls, budgets and checks) and the
thresholds the checks apply; what the check does, as data, before anything is validated or run (bench/gpu.py)."""

from __future__ import annotations

import shlex
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

TRAIN_STEPS = 300  # MAT steps per CUDA run
COMPARE_STEPS = 30  # first steps compared between CUDA (bf16) and CPU (fp32)
EVAL_EPISODES = 100
TORCHRUN_STEPS = 20
PAPER_CELL_STEPS = 21_023 * 6  # ALFRED train annotations x 6 epochs, batch of one episode (the paper's cell)

# Loss-curve tolerance (CUDA bf16 vs CPU fp32, `loss` of the first 30 steps, same seed, data order and init).
# The two runs cannot agree bit for bit: CUDA draws dropout masks from its own generator, and bf16 keeps 8
# mantissa bits (~0.4 % per rounding). Measured on CPU (fp32 both times, valid_seen, --lm minilm, MAT
# defaults), the same 30 steps with only the dropout stream reseeded differ by a mean relative |Δloss| of
# 0.39 % (median 0.31 %, max 1.43 %). The tolerance is about 5x that mean and 3.5x that max, room for the
# bf16 rounding on top; a wrong data order is far outside it (consecutive episodes' losses differ by ~5-10 %),
# and so are NaN, an unscaled loss or a wrong model. It does not detect a missing update over 30 steps.
LOSS_TOL_MEAN = 0.02  # mean over the 30 steps of |loss_cuda - loss_cpu| / |loss_cpu|
LOSS_TOL_MAX = 0.05  # the same, at any single step

# MAT diagnostics under bf16, as the MAT issue's thresholds: every step's δ/φ ratios in (0.01, 1), mean KL
# at least 1e-4 and a positive mean adversarial gain.
RATIO_RANGE = (0.01, 1.0)
KL_MIN = 1e-4


@dataclass
class Action:
    """One thing a step does: a command line (`argv`) or a library call (`call` + `kwargs`)."""

    argv: list[str] | None = None
    call: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    log: str = ""  # where the command's output goes (work/logs/...)
    rc: int | None = None
    seconds: float | None = None
    error: str = ""  # the validation error (dry run) or the failure (real run)
    result: dict | None = None  # what a call returned

    def describe(self) -> dict:
        """The JSON form: the exact command (argv and a shell line) or the call with its arguments."""
        d = {k: v for k, v in asdict(self).items() if v not in (None, "", {}) or k in ("rc", "error")}
        if self.argv:
            d["shell"] = shlex.join(self.argv)
        return d


@dataclass
class Check:
    """A pass/fail condition of a step; `pass_` is None until the real run evaluates it."""

    name: str
    description: str
    pass_: bool | None = None
    detail: dict = field(default_factory=dict)


@dataclass
class Step:
    """A numbered step of the check: its actions, its time budget and its checks."""

    name: str
    budget_s: float
    actions: list[Action]
    checks: list[Check]
    skip: str = ""  # why the step does not run (e.g. one GPU for the 2-process torchrun)
    seconds: float | None = None
    status: str = "planned"  # planned | ok | failed | skipped


def alfredmat_argv(*args: str) -> list[str]:
    """`alfredmat ARGS` through this interpreter (the venv that is being checked)."""
    return [sys.executable, "-m", "alfredmat", *args]


def plan(work: Path, alfred_src: Path, gpus: int, workers: int = 8) -> list[Step]:
    """The five steps with their exact commands, budgets (seconds, 480 in all) and checks.

    Budgets from the CPU run of the same commands here (2 shared cores): preprocess 7 s; MiniLM MAT 0.35 s
    a step on CPU; eval ~0.75 s an episode on one CPU thread plus ~8 s start-up (the world is CPU-bound on
    any machine, so 100 episodes twice is the longest step). The GPU steps are guesses until the first run.
    """
    alfred, shards, runs, logs = work / "alfred", work / "shards", work / "runs", work / "logs"
    train_common = ("--shards", str(shards / "valid_seen"), "--no-progress")
    bert_lm = work / "lm" / "bert-base-random"
    bert, minilm, minilm_cpu, ddp = (runs / n for n in ("bert-cuda", "minilm-cuda", "minilm-cpu", "ddp"))
    eval_common = ("--alfred-root", str(alfred), "--split", "unseen", "--run", str(bert),
                   "--limit", str(EVAL_EPISODES), "--no-progress")
    no_error = lambda: Check("no_error", "every command exits 0 and every call returns")
    budget = lambda: Check("within_budget", "the step ends within its time budget")
    steps = [
        Step("1_preprocess", 30, [
            Action([sys.executable, str(alfred_src / "unpack.py"), str(alfred)], log=str(logs / "unpack.log")),
            Action(alfredmat_argv("preprocess", "--alfred-root", str(alfred), "--out", str(shards),
                                  "--splits", "valid_seen", "--workers", str(workers)),
                   log=str(logs / "preprocess.log"))],
            [no_error(), budget()]),
        Step("2_train", 180, [
            Action(call="make_bert_base_lm", kwargs={"out": str(bert_lm)}),
            Action(alfredmat_argv("train", *train_common, "--out", str(bert), "--lm", str(bert_lm),
                                  "--device", "cuda", "--max-steps", str(TRAIN_STEPS)), log=str(logs / "bert-cuda.log")),
            Action(alfredmat_argv("train", *train_common, "--out", str(minilm), "--lm", "minilm",
                                  "--device", "cuda", "--max-steps", str(TRAIN_STEPS)),
                   log=str(logs / "minilm-cuda.log")),
            Action(alfredmat_argv("train", *train_common, "--out", str(minilm_cpu), "--lm", "minilm",
                                  "--device", "cpu", "--max-steps", str(COMPARE_STEPS)),
                   log=str(logs / "minilm-cpu.log"))],
            [no_error(), budget(),
             Check("bf16_on_cuda", "both CUDA runs' config.toml say device cuda and bf16 true (autocast on)",
                   detail={"runs": [str(bert), str(minilm)]}),
             Check("loss_curves_agree", f"`loss` of the first {COMPARE_STEPS} steps, CUDA bf16 vs CPU fp32 (MiniLM): "
                   f"mean relative difference <= {LOSS_TOL_MEAN}, every step <= {LOSS_TOL_MAX} (dropout streams "
                   "differ between the devices; see LOSS_TOL_* in alfredmat/bench/gpu_plan.py)",
                   detail={"cuda": str(minilm), "cpu": str(minilm_cpu), "tol_mean": LOSS_TOL_MEAN,
                           "tol_max": LOSS_TOL_MAX}),
             Check("mat_diagnostics_bf16", f"both CUDA runs, all {TRAIN_STEPS} steps: delta_ratio_l/g/s in "
                   f"{RATIO_RANGE} (open), mean kl >= {KL_MIN}, mean adv_gain > 0, every logged value finite",
                   detail={"runs": [str(bert), str(minilm)], "cpu_fp32_reference": str(minilm_cpu)})]),
        Step("3_eval", 150, [
            Action(alfredmat_argv("eval", *eval_common, "--device", "cuda", "--out", str(work / "eval" / "cuda")),
                   log=str(logs / "eval-cuda.log")),
            Action(alfredmat_argv("eval", *eval_common, "--device", "cpu", "--out", str(work / "eval" / "cpu")),
                   log=str(logs / "eval-cpu.log"))],
            [no_error(), budget(),
             Check("evaluates_on_cpu", f"the CUDA checkpoint evaluates on CPU: results.json with {EVAL_EPISODES} "
                   "episodes and no unreadable ones", detail={"results": str(work / "eval" / "cpu" / "results.json")})]),
        Step("4_bench", 60, [Action(call="time_steps", kwargs={"device": "cuda", "lm": "bert-base", "repeats": 5,
                                                               "naive_repeats": 2})],
             [no_error(), budget(),
              Check("timings_recorded", "clean, MAT fused and MAT naive step times on CUDA are positive")]),
        Step("5_torchrun", 60, [
            Action([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                    "-m", "alfredmat", "train", *train_common, "--out", str(ddp), "--lm", "minilm",
                    "--device", "cuda", "--batch-size", "2", "--max-steps", str(TORCHRUN_STEPS)],
                   log=str(logs / "torchrun.log"))],
            [no_error(), budget(),
             Check("ddp_trains", f"nccl over 2 GPUs: metrics.jsonl has {TORCHRUN_STEPS} steps, all losses finite",
                   detail={"run": str(ddp)})],
            skip="" if gpus >= 2 else f"skipped: 2-process torchrun needs 2 GPUs for nccl, {gpus} present"),
    ]
    return steps
