"""`alfredmat bench ...`: the benchmarks' commands, generated from alfredmat/bench/config.py like the others
(alfredmat/cli.py adds them to the command line as `bench`)."""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Any

import typer

from alfredmat.bench.config import BenchEvalConfig, BenchPreprocessConfig, BenchTrainConfig, GpuCheckConfig
from alfredmat.cli_errors import FAILED, fail
from alfredmat.cli_options import config_options, options

bench_app = typer.Typer(help="Benchmarks: speed and size figures measured in one run.", no_args_is_help=True)
JSON_HELP = "Print one JSON object."


@bench_app.command("preprocess", epilog="Example: alfredmat bench preprocess --alfred-root ~/alfred --json")
@config_options(options(BenchPreprocessConfig))
def bench_preprocess(as_json: bool = typer.Option(False, "--json", help=JSON_HELP), **settings: Any) -> None:
    """Time preprocessing from scratch: trajectories/s and output MB."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.bench.preprocess import bench

    cfg = BenchPreprocessConfig(**settings)
    try:
        result = bench(cfg.alfred_root, cfg.splits, cfg.workers)
    except (ValueError, AlfredRootError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps(asdict(result)))
    else:
        typer.echo(f"{result.trajectories} trajectories in {result.seconds} s = {result.trajectories_per_s} traj/s "
                   f"with {result.workers} workers; {result.output_mb} MB written")


@bench_app.command("train", epilog="Example: alfredmat bench train --json")
@config_options(options(BenchTrainConfig))
def bench_train(as_json: bool = typer.Option(False, "--json", help=JSON_HELP), **settings: Any) -> None:
    """Time one training step (10-subgoal episode, BERT-base-sized random LM): clean, MAT α=7 fused, naive;
    and the CPU configuration (--lm tiny and --lm minilm, 4 real-sized episodes): clean, MAT α=7 fused."""
    from alfredmat.bench.train import run

    r = run(BenchTrainConfig(**settings))
    if as_json:
        typer.echo(json.dumps(r))
        return
    typer.echo(f"clean {r['clean_ms']} ms, MAT fused {r['mat_fused_ms']} ms ({r['fused_over_clean']}x clean), "
               f"MAT naive {r['mat_naive_ms']} ms ({r['naive_over_fused']}x fused), {r['threads']} threads")
    for lm in ("tiny", "minilm"):
        c = r["cpu"][lm]
        typer.echo(f"CPU config --lm {lm}, {r['cpu']['episodes']} episodes: clean {c['clean_ms']} ms, "
                   f"MAT fused {c['mat_fused_ms']} ms ({c['fused_over_clean']}x clean)")
    h = r["headline"]
    typer.echo(f"headline recipe (--lm minilm --lm-frozen --batch-size 4): HLSM {h['hlsm_steps_per_s']} steps/s, "
               f"MAT {h['mat_steps_per_s']} steps/s ({h['mat_over_hlsm']}x HLSM's step); load {r['load_1min']}")


@bench_app.command("gpu", epilog="Examples: alfredmat bench gpu --out docs/results/gpu/summary.json (on a GPU machine, "
                                  "~8 min) | alfredmat bench gpu --dry-run --out /tmp/gpu-plan.json (anywhere, seconds)")
@config_options(options(GpuCheckConfig))
def bench_gpu(ctx: typer.Context, **settings: Any) -> None:
    """The CUDA path run for real once: preprocess, train (CUDA bf16 vs CPU fp32), eval, step times, torchrun."""
    from alfredmat.bench.gpu import NoCudaError
    from alfredmat.bench.gpu import run as run_check

    cfg = GpuCheckConfig(**settings)
    try:  # the planned commands are checked against the whole command line, this command's root
        s = run_check(cfg, ctx.find_root().command)
    except NoCudaError as e:
        fail(str(e), code=FAILED)
    for step in s["steps"]:
        checks = ", ".join(f"{c['name']} {'-' if c['pass'] is None else 'pass' if c['pass'] else 'FAIL'}"
                           for c in step["checks"])
        typer.echo(f"{step['name']} ({step['budget_s']:.0f} s budget, {len(step['actions'])} actions): "
                   f"{step['skip'] or step['status']}; {checks}")
    if s["validation_errors"]:
        fail(f"{len(s['validation_errors'])} problem(s) in the plan, first: {s['validation_errors'][0]} -> {cfg.out}",
             code=FAILED)
    typer.echo(f"{'planned and validated' if s['dry_run'] else 'passed' if s['passed'] else 'FAILED'} -> {cfg.out}")
    if not s["dry_run"] and not s["passed"]:
        raise typer.Exit(FAILED)


@bench_app.command("eval", epilog="Examples: alfredmat bench eval --alfred-root ~/alfred --split unseen --json | "
                                   "alfredmat bench eval --alfred-root ~/alfred --run runs/mat --perception oracle,high "
                                   "--every 3")
@config_options(options(BenchEvalConfig))
def bench_eval(as_json: bool = typer.Option(False, "--json", help=JSON_HELP), **settings: Any) -> None:
    """Time the evaluation of a whole split in the symbolic world (episodes/s, SR, GC), per perception profile."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.bench.eval import run_bench

    try:
        r = run_bench(BenchEvalConfig(**settings))
    except (ValueError, FileNotFoundError, AlfredRootError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps(r))
    elif "subgoal_evaluations" in r:
        typer.echo(f"{r['episodes']} episodes ({r['subgoal_evaluations']} subgoal evaluations): task mode "
                   f"{r['task_s_per_episode']} s/episode, subgoal mode {r['subgoal_s_per_episode']} s/episode "
                   f"({r['ratio']}x; {r['subgoal_s_per_evaluation']} s per subgoal evaluation)")
    else:
        for p in r.get("profiles", {r["perception"]: r}).values():
            typer.echo(f"{p['perception']}: {p['episodes']} episodes in {p['seconds']} s = {p['episodes_per_s']} ep/s "
                       f"({p['seconds_ratio']}x the first); SR {p['SR']:.4f}, GC {p['GC']:.4f}, "
                       f"PLW-SR {p['PLW_SR']:.4f}")
