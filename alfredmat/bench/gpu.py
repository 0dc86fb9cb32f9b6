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
"""

from __future__ import annotations

import inspect
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from alfredmat.bench.config import DEFAULT_ALFRED_SRC, REPO, GpuCheckConfig  # noqa: F401 (re-exported)
from alfredmat.evaluate.records import RunDir
from alfredmat.util.log import get_logger

log = get_logger(__name__)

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
                   "differ between the devices; see LOSS_TOL_* in alfredmat/bench/gpu.py)",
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


# --- validation (the dry run) ------------------------------------------------------------------------------
def parse_cli(app: Any, args: list[str]) -> None:
    """Parse `alfredmat ARGS` with the CLI's own typer `app` (or its click command), without running it
    (ValueError if it refuses).

    Unknown options, bad choices (the options' callbacks run) and missing required options all fail here. The
    command line hands its app in (`run(cfg, app)`), so this module does not import the CLI that imports it.
    """
    import typer.main

    # typer 0.29 vendors its own click, so the classes are recognised by their methods, not by `import click`.
    cmd: Any = app if hasattr(app, "make_context") else typer.main.get_command(app)  # a click command, or typer's app
    ctx = cmd.context_class(cmd, info_name="alfredmat")
    args = list(args)
    try:
        while hasattr(cmd, "list_commands"):  # a group: descend to the named command
            if not args:
                raise ValueError("no command given")
            sub = cmd.get_command(ctx, args[0])
            if sub is None:
                raise ValueError(f"no such command {args[0]!r}")
            name, args = args[0], args[1:]
            if hasattr(sub, "list_commands"):
                ctx = sub.context_class(sub, info_name=name, parent=ctx)
            else:
                with sub.make_context(name, args, parent=ctx):
                    pass
            cmd = sub
    except Exception as e:  # click's UsageError family (NoSuchOption, BadParameter, MissingParameter)
        if not hasattr(e, "format_message"):
            raise
        raise ValueError(e.format_message()) from None


def validate_argv(app: Any, argv: list[str]) -> None:
    """Validate one planned command line: alfredmat's part by parse_cli, torchrun's by its argparse, scripts exist."""
    if argv[1:3] == ["-m", "alfredmat"]:
        parse_cli(app, argv[3:])
    elif argv[1:3] == ["-m", "torch.distributed.run"]:
        from torch.distributed.run import get_args_parser

        i = argv.index("-m", 3)
        try:
            get_args_parser().parse_args(argv[3:i] + ["dummy.py"])
        except SystemExit:
            raise ValueError(f"torchrun refuses its options {argv[3:i]}") from None
        if argv[i + 1] != "alfredmat":
            raise ValueError(f"torchrun should run -m alfredmat, not {argv[i + 1]!r}")
        parse_cli(app, argv[i + 2:])
    elif not Path(argv[1]).is_file():
        raise ValueError(f"script {argv[1]} does not exist")


def validate(steps: list[Step], work: Path, alfred_src: Path, app: Any) -> list[str]:
    """Every action of the plan checked without CUDA (command lines by the CLI's `app`); returns the errors (each also set on its action)."""
    errors = []
    if work.exists() and any(work.iterdir()):
        errors.append(f"work directory {work} is not empty (train refuses non-empty run directories)")
    elif not os.access(next(p for p in [work, *work.parents] if p.exists()), os.W_OK):
        errors.append(f"work directory {work} cannot be created")
    if not (alfred_src / "unpack.py").is_file():
        errors.append(f"the ALFRED data is missing: {alfred_src}/unpack.py")
    for step in steps:
        for a in step.actions:
            try:
                if a.argv:
                    validate_argv(app, a.argv)
                else:
                    fn = CALLS.get(a.call or "")
                    if fn is None:
                        raise ValueError(f"no such call {a.call!r}")
                    try:
                        inspect.signature(fn).bind(**a.kwargs)
                    except TypeError as e:
                        raise ValueError(f"{a.call}: {e}") from None
                    if a.call == "make_bert_base_lm":
                        from alfredmat.model.language import minilm_path

                        minilm_path()  # its tokenizer (bert-base-uncased's vocabulary) is needed
                    if a.kwargs.get("lm", "bert-base") not in LMS:
                        raise ValueError(f"{a.call}: lm must be one of {', '.join(LMS)}")
            except ValueError as e:
                a.error = str(e)
                errors.append(f"{step.name}: {e}")
    return errors


# --- library calls ------------------------------------------------------------------------------------------
def make_bert_base_lm(out: str) -> dict:
    """A BERT-base-sized LM with random weights (`BertConfig()`, seed 0; nothing downloaded) saved for `--lm OUT`.

    The tokenizer is all-MiniLM-L6-v2's, which is bert-base-uncased's vocabulary (30,522 = BertConfig's).
    """
    import torch
    from transformers import AutoModel, BertConfig

    from alfredmat.model.language import load_minilm

    torch.manual_seed(0)
    _, tokenizer = load_minilm()
    model = AutoModel.from_config(BertConfig())
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return {"parameters": sum(p.numel() for p in model.parameters()), "path": out}


def _lms() -> dict:
    """The LM shapes time_steps can build (bert-base: `BertConfig()`; tiny: the `--lm tiny` shape, for tests)."""
    from transformers import BertConfig

    from alfredmat.bench.train import CPU_LMS

    return {"bert-base": BertConfig(), "tiny": CPU_LMS["tiny"]}


LMS = ("bert-base", "tiny")


def time_steps(device: str = "cuda", lm: str = "bert-base", repeats: int = 5, naive_repeats: int = 2,
               alpha: int = 7, bf16: bool = True) -> dict:
    """Median ms of a full training step (zero_grad, passes, fused Adam) as `bench train`, on `device`.

    `bench train` times on CPU only; here the model and batch are on `device`, bf16 autocast is on as in
    `train` on CUDA, and the clock waits for the device (cuda.synchronize). Two untimed warm-ups each.
    """
    import torch
    from transformers import AutoModel

    from alfredmat.adversarial import AdversarialConfig, adversarial_step
    from alfredmat.bench.train import BenchTrainConfig, synthetic_batch
    from alfredmat.model import ModelConfig, SubgoalModel
    from alfredmat.train import OptimConfig, make_optimizer

    dev = torch.device(device)
    cfg = BenchTrainConfig(repeats=repeats, naive_repeats=naive_repeats, alpha=alpha)
    lm_cfg = _lms()[lm]
    torch.manual_seed(cfg.seed)
    model = SubgoalModel(ModelConfig(), AutoModel.from_config(lm_cfg)).to(dev).train()
    batch = synthetic_batch(cfg, vocab=lm_cfg.vocab_size).to(dev)
    amp = torch.bfloat16 if dev.type == "cuda" and bf16 else None
    opt = make_optimizer(model, OptimConfig())
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    variants = {"clean": AdversarialConfig(perturb=()), "mat_fused": AdversarialConfig(alpha=alpha),
                "mat_naive": AdversarialConfig(alpha=alpha, impl="naive")}
    rounds = {"clean": repeats, "mat_fused": repeats, "mat_naive": naive_repeats}

    def once(adv: AdversarialConfig) -> float:
        sync()
        start = time.perf_counter()
        opt.zero_grad(set_to_none=False)
        adversarial_step(model, batch, adv, amp)
        opt.step()
        sync()
        return (time.perf_counter() - start) * 1000

    for adv in variants.values():
        once(adv), once(adv)
    times: dict[str, list[float]] = {k: [] for k in variants}
    for r in range(max(rounds.values())):  # interleaved, as bench train
        for name, adv in variants.items():
            if r < rounds[name]:
                times[name].append(once(adv))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {**{f"{k}_ms": round(v, 2) for k, v in med.items()},
            "fused_over_clean": round(med["mat_fused"] / med["clean"], 3),
            "naive_over_fused": round(med["mat_naive"] / med["mat_fused"], 3),
            "device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu", "bf16": amp is not None,
            "lm": lm, "lm_parameters": sum(p.numel() for p in model.lm_parameters())}


CALLS: dict[str, Callable[..., dict]] = {"make_bert_base_lm": make_bert_base_lm, "time_steps": time_steps}


# --- the checks (real run) ---------------------------------------------------------------------------------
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


# --- running ------------------------------------------------------------------------------------------------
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
