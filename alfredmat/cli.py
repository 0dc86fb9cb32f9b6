"""The `alfredmat` command line: each command turns options into a config and calls one job function."""

from __future__ import annotations

import errno
import json
import os
import re
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any, Literal, NoReturn

import typer
from typer._click import exceptions as click_errors  # typer's own copy of click (typer >= 0.20)
from typer.core import TyperGroup

from alfredmat.util.errors import UnreadableFileError
from alfredmat.util.lock import LockedError
from alfredmat.util.log import get_logger

log = get_logger(__name__)


def os_error_line(e: OSError) -> str:
    """An OSError as the user's problem: the path and what the system said ('is a file' where a
    directory was wanted)."""
    name = e.filename if e.filename is not None else ""
    if e.errno in (errno.EEXIST, errno.ENOTDIR) and name:
        p = Path(name)
        for cand in (p, *p.parents):
            if cand.is_file():
                return f"{cand} is a file, not a directory (choose another --out)"
    return f"{name}: {e.strerror or e}" if name else str(e)


class OneLineErrors(TyperGroup):
    """Every error a user can cause ends as one line `Error: ...` on stderr, whatever the command: click's
    usage errors (exit 2; not rich's boxed panel), a damaged input file (`UnreadableFileError`), an output
    directory another process holds (`LockedError`), a file system refusing a write (exit 2)."""

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click_errors.NoArgsIsHelpError as e:
            e.show()  # the help text
            sys.exit(e.exit_code)
        except click_errors.ClickException as e:
            ctx = getattr(e, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if isinstance(e, click_errors.UsageError) and ctx else ""
            typer.echo(f"Error: {e.format_message()}{hint}", err=True)
            sys.exit(e.exit_code)
        except typer.Abort:
            typer.echo("Error: aborted", err=True)
            sys.exit(FAILED)
        except (UnreadableFileError, LockedError) as e:
            typer.echo(f"Error: {e}", err=True)
            sys.exit(USAGE)
        except OSError as e:
            typer.echo(f"Error: {os_error_line(e)}", err=True)
            sys.exit(USAGE)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="alfredmat",
    help="MAT for ALFRED without the simulator: preprocess, train, eval, grid, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=OneLineErrors,
)
bench_app = typer.Typer(help="Benchmarks: speed and size figures measured in one run.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")

# Options with a fixed set of values: shown in --help as <a|b|c>, and anything else is a usage error.
# They repeat the job modules' constants (importing those would load torch at start-up); tests/test_cli.py
# checks that they agree.
AdvOptimizer = Literal["mat", "villa", "reference", "rdrop"]  # alfredmat.adversarial.OPTIMIZERS
AdvImpl = Literal["auto", "fused", "naive"]  # alfredmat.adversarial.IMPLS
AdvStep = Literal["literal", "scaled"]  # alfredmat.adversarial.STEPS
LMReadout = Literal["cls", "mean"]  # alfredmat.model.config.LM_READOUTS
TrainDevice = Literal["auto", "cpu", "cuda"]  # TrainConfig.device
Device = Literal["cpu", "cuda"]  # eval, viz
Policy = Literal["model", "expert"]  # alfredmat.evaluate.job.POLICIES
ExpertNav = Literal["expert", "computed", "replay"]  # alfredmat.sim.expert.EXPERT_NAV
Launcher = Literal["local", "submitit"]
Cluster = Literal["slurm", "local"]


# Exit codes, the same in every command: 0 done; USAGE (2, click's own code for a bad option) when the
# command cannot start: a bad option or combination, a missing or unusable input path (ALFRED root,
# shards, run, checkpoint, spec), an output directory holding another run; FAILED (1) when the job ran
# and did not succeed: rejected trajectories under --strict, failed grid cells, a refused submission, a
# GPU check without CUDA or with failed checks.
USAGE = 2
FAILED = 1


def fail(message: str, code: int = USAGE) -> NoReturn:
    """Print a one-line error and exit: bad options and bad input never show a traceback."""
    typer.echo(f"Error: {message}", err=True)
    raise typer.Exit(code)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"alfredmat {version('alfredmat')}")
        raise typer.Exit()


@app.callback()
def main_options(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """MAT for ALFRED without the simulator: preprocess, train, eval, grid, report."""


def split_list(value: str) -> tuple[str, ...]:
    """'a,b,c' → ('a', 'b', 'c')."""
    return tuple(v.strip() for v in value.split(",") if v.strip())


# --- preprocess and eval: their tables of flags ------------------------------------------------------
# Each option of `preprocess` sets the PreprocessConfig field of its name, each option of `eval` the
# EvalConfig field of its name: option → its default (... = required), the field's default except where
# the command line has its own, listed with the reason in EVAL_OWN_DEFAULTS (preprocess has none). Written
# here, not read from the dataclasses, so that --help imports no job; tests/test_cli.py checks both tables
# against the dataclasses, as it checks TRAIN_FLAGS. Options that are no field (--progress, --json) are
# the commands' own.
PREPROCESS_FLAGS: dict[str, Any] = {
    "alfred_root": ..., "out": ..., "splits": "train,valid_seen,valid_unseen", "workers": max(1, os.cpu_count() or 1),
    "strict": False, "chunk_size": 256, "inventory": None, "perception": "oracle", "perception_seed": 0,
}
EVAL_FLAGS: dict[str, Any] = {
    "alfred_root": ..., "split": "unseen", "run": None, "checkpoint": None, "out": None, "policy": "model",
    "limit": None, "every": 1, "sample": False, "seed": 0, "shards": None, "device": "cpu", "max_subgoals": None,
    "dump_states": False, "dump_observations": False, "expert_nav": "expert", "inventory": None,
    "perception": "oracle", "perception_seed": 0, "language": "original", "language_seed": 0,
}
EVAL_OWN_DEFAULTS = {
    "split": "EvalConfig.split is required; the command scores the unseen fold unless told",
    "out": "EvalConfig.out is required; the command writes into --run (RUN/eval/<split>) unless told",
    "policy": "EvalConfig.policy is expert (its library callers replay the demonstrations); the command "
              "scores a trained run, and asks for --policy expert",
}


@app.command(epilog="Example: alfredmat preprocess --alfred-root ~/alfred --out shards --splits valid_seen,valid_unseen")
def preprocess(
    ctx: typer.Context,
    alfred_root: str = typer.Option(PREPROCESS_FLAGS["alfred_root"], help="ALFRED checkout (data/json_2.1.0, "
                                                                          "data/splits, gen/layouts)."),
    out: str = typer.Option(PREPROCESS_FLAGS["out"], help="Output directory; one sub-directory of shards per split."),
    splits: str = typer.Option(PREPROCESS_FLAGS["splits"], help="Comma-separated splits."),
    workers: int = typer.Option(PREPROCESS_FLAGS["workers"], help="Worker processes."),
    strict: bool = typer.Option(PREPROCESS_FLAGS["strict"], help="Exit 1 if any trajectory is rejected."),
    chunk_size: int = typer.Option(PREPROCESS_FLAGS["chunk_size"], help="Trajectories per shard file."),
    inventory: str | None = typer.Option(PREPROCESS_FLAGS["inventory"],
                                         help="Static-object inventory file (default: built from the root's train + "
                                              "valid plans once, cached; copied to OUT)."),
    perception: str = typer.Option(PREPROCESS_FLAGS["perception"],
                                   help="Perception profile of the states (maps): oracle | low | medium | high | "
                                        "FILE.toml; the targets stay the expert's; recorded in the manifest."),
    perception_seed: int = typer.Option(PREPROCESS_FLAGS["perception_seed"],
                                        help="Seed of the maps' perception noise (per trajectory)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
) -> None:
    """Expert demos -> Parquet shards (trajectories, annotations, subgoals with states and 3-D masks).

    The maps are the symbolic world's replay of the expert's own steps (the same code as `eval`).
    Resumable: rerun the same command after an interruption and finished shards are kept.
    """
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.preprocess.run import PreprocessConfig, run

    options = {k: v for k, v in ctx.params.items() if k in PREPROCESS_FLAGS}
    try:
        reports = run(PreprocessConfig(**{**options, "splits": split_list(splits)}))
    except (ValueError, AlfredRootError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps({"out": out, "splits": [{"split": r.split, "counts": r.counts, "rejected": len(r.rejected),
                                                       "seconds": round(r.seconds, 1)} for r in reports]}))
    for r in [] if as_json else reports:
        typer.echo(f"{r.split}: {r.counts['trajectories']} trajectories, {r.counts['annotations']} annotations, "
                   f"{r.counts['subgoals']} subgoals, {len(r.rejected)} rejected ({r.seconds:.1f} s)")
    rejected = sum(len(r.rejected) for r in reports)
    if strict and rejected:
        fail(f"{rejected} trajectories rejected (--strict); see manifest.json", code=FAILED)


@bench_app.command("preprocess", epilog="Example: alfredmat bench preprocess --alfred-root ~/alfred --json")
def bench_preprocess(
    alfred_root: str = typer.Option(..., help="ALFRED checkout."),
    splits: str = typer.Option("train,valid_seen,valid_unseen", help="Comma-separated splits."),
    workers: int = typer.Option(os.cpu_count() or 1, help="Worker processes."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Time preprocessing from scratch: trajectories/s and output MB."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.bench.preprocess import bench

    try:
        result = bench(alfred_root, split_list(splits), workers)
    except (ValueError, AlfredRootError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps(asdict(result)))
    else:
        typer.echo(f"{result.trajectories} trajectories in {result.seconds} s = {result.trajectories_per_s} traj/s "
                   f"with {result.workers} workers; {result.output_mb} MB written")


@app.command(epilog="Example: alfredmat synth --out synth_alfred --scenes 8 --episodes-per-scene 6 --seed 0")
def synth(
    out: str = typer.Option(..., help="Root to write (data/json_2.1.0, data/splits/oct21.json, gen/layouts)."),
    scenes: int = typer.Option(8, help="Rooms to generate; the last quarter is the unseen split."),
    episodes_per_scene: int = typer.Option(6, help="Expert trajectories per room (3 annotations each)."),
    seed: int = typer.Option(0, help="Random seed: the same seed writes byte-identical files."),
) -> None:
    """Generate a procedural mini-ALFRED (rooms, expert demos of all 7 task types) in ALFRED's format."""
    from alfredmat.synth import SynthConfig, run

    try:
        summary = run(SynthConfig(out, scenes, episodes_per_scene, seed))
    except (ValueError, FileExistsError) as e:
        fail(str(e))
    counts = ", ".join(f"{k} {v}" for k, v in summary["trajectories"].items())
    typer.echo(f"{out}: {counts} trajectories ({summary['seconds']:.1f} s)")


@app.command(epilog="Example: alfredmat report runs/grid/*/ --out report --format md,csv,tex")
def report(
    run_dirs: list[str] = typer.Argument(..., help="Run directories (each with config.toml and eval/<split>/)."),
    out: str = typer.Option("report", help="Output directory."),
    format: str = typer.Option("md,csv,tex", help="Comma-separated formats: md, csv, tex."),
    archive: str | None = typer.Option(None, help="Also write slim copies of the reported runs here (per-episode "
                                       "outcomes, F1, configs, MAT diagnostics; ~0.1 MB a split), which this command "
                                       "reads like the runs: small enough to commit next to the report."),
    baseline: str | None = typer.Option(None, help="Compare every row with this one (its grid name, e.g. mat-lgs-a7) "
                                        "instead of HLSM: the ablation rows against full MAT. Robustness stays "
                                        "against HLSM."),
    primary: str | None = typer.Option(None, help="The run set's primary comparison, declared in advance: this row "
                                       "(its grid name, e.g. mat-lgs-a7) against the baseline on valid-unseen SR, "
                                       "reported first and unadjusted; every other comparison is exploratory."),
    as_json: bool = typer.Option(False, "--json", help="Print the files written and the runs left out as one JSON "
                                                       "object."),
) -> None:
    """The paper's tables (Table 3 and 4 analogs, SR per task type) and the SR-vs-alpha plot."""
    from alfredmat.report import ReportError, archive_runs, build_report, write_report
    from alfredmat.util.provenance import write_record

    try:
        rep = build_report(run_dirs, baseline, primary)
        files = write_report(rep, out, split_list(format))
        files.append(write_record(out))  # the provenance record (command, commit, versions)
        if archive:
            files += archive_runs(rep, archive)
    except ReportError as e:
        fail(str(e))
    for why in rep.skipped:
        log.warning(f"alfredmat report: left out {why}")
    if as_json:
        typer.echo(json.dumps({"files": [str(f) for f in files], "skipped": rep.skipped}))
        return
    for f in files:
        typer.echo(str(f))


def _perturb_option(value: str | None) -> tuple[str, ...] | None:
    """Validate --perturb early: any of l, g, s (comma-separated or not) or none; an empty value (an
    unset shell variable) is an error, not the baseline."""
    if value is None:
        return None
    if not value.strip():
        raise typer.BadParameter("empty: give any of l, g, s (e.g. l,g,s), or none for no perturbation")
    from alfredmat.condition import parse_perturb

    try:
        return parse_perturb(value)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None


# --- train: one table of flags ---------------------------------------------------------------------
# Each `alfredmat train` option sets one TrainConfig field: option → (dotted field, its default as the
# help shows it). The options default to None, so that the field's default (or the --config file's, or
# the resumed run's value) applies. The defaults are written here, not read from TrainConfig, so that
# the command line starts without importing torch; tests/test_cli.py checks that the table, the options
# and TrainConfig agree. Fields without a flag are set with --config (a run's config.toml layout).
TRAIN_FLAGS: dict[str, tuple[str, str]] = {
    "shards": ("data.shards", ""), "lm": ("lm.name", "bert-base-uncased"), "lm_frozen": ("lm.frozen", "--lm-trainable"),
    "perturb": ("adversarial.perturb", "l,g,s"), "alpha": ("adversarial.alpha", "7"),
    "adv_optimizer": ("adversarial.optimizer", "mat"), "adv_impl": ("adversarial.impl", "auto"),
    "eta": ("adversarial.eta", "0.001"), "rho1": ("adversarial.rho1", "0.9"), "rho2": ("adversarial.rho2", "0.999"),
    "step": ("adversarial.step", "literal"), "epsilon_ratio": ("adversarial.epsilon_ratio", "0.03"),
    "epsilon_ratio_l": ("adversarial.epsilon_ratio_l", "0"), "epsilon_ratio_g": ("adversarial.epsilon_ratio_g", "0"),
    "epsilon_ratio_s": ("adversarial.epsilon_ratio_s", "0"), "epsilon": ("adversarial.epsilon", "0"),
    "kl_weight": ("adversarial.kl_weight", "1.5"), "epochs": ("epochs", "6"), "batch_size": ("data.batch_size", "1"),
    "lr": ("optim.lr", "5e-5"), "lm_lr": ("optim.lm_lr", "2e-5"), "lm_warmup_steps": ("optim.lm_warmup_steps", "30000"),
    "lm_decay_steps": ("optim.lm_decay_steps", "50000"), "seed": ("seed", "0"), "max_steps": ("max_steps", "0"),
    "checkpoint_every": ("checkpoint_every", "0"), "limit_episodes": ("data.limit_episodes", "0"),
    "workers": ("data.workers", "0"), "device": ("device", "auto"), "progress": ("progress", "--progress"),
    "lm_readout": ("model.lm_readout", "cls"),
}


def show_default(value: object, decls: str = "") -> str:
    """A default as TRAIN_FLAGS writes it: 5e-5 not 5e-05, l,g,s for a tuple, the flag for a boolean."""
    if isinstance(value, bool):
        on, _, off = decls.partition("/")
        return (on if value else off).strip()
    if isinstance(value, tuple):
        return ",".join(value) or "none"
    if isinstance(value, float):
        return re.sub(r"e([+-])0*(\d)", r"e\1\2", f"{value:g}").replace("e+", "e")
    return str(value)


def train_option(name: str, help: str, *decls: str, **kwargs: Any) -> Any:
    """The `train` option `name` of TRAIN_FLAGS; `{default}` in `help` becomes its field's default."""
    return typer.Option(None, *decls, help=help.format(default=TRAIN_FLAGS[name][1]), **kwargs)


@app.command(epilog="Examples: alfredmat train --shards shards/train --out runs/mat --lm tiny --perturb l,g,s --alpha 7 | "
                    "alfredmat train --shards shards/train --out runs/hlsm --perturb none | "
                    "torchrun --nproc_per_node 2 -m alfredmat train --shards shards/train --out runs/ddp --lm tiny --batch-size 2")
def train(
    ctx: typer.Context,
    out: str = typer.Option(..., help="Run directory; must be new or empty unless --resume."),
    shards: str | None = train_option("shards", "Training split directory (manifest.json + Parquet shards)."),
    lm: str | None = train_option("lm", "Language model (default {default}): bert-base-uncased (local cache only), "
                                        "tiny (small BERT built offline), minilm (pretrained all-MiniLM-L6-v2, "
                                        "extra alfredmat\\[minilm]), or a local PATH."),
    lm_frozen: bool | None = train_option("lm_frozen", "Freeze the LM and cache instruction embeddings (default "
                                                       "{default}).", "--lm-frozen/--lm-trainable"),
    lm_readout: LMReadout | None = train_option("lm_readout", "The instruction vector: cls (the first token's) | mean "
                                                              "(over its tokens) (default {default})."),
    perturb: str | None = train_option("perturb", "Perturbed embeddings: any of l,g,s, or none = HLSM (default "
                                                  "{default}).", callback=_perturb_option),
    alpha: int | None = train_option("alpha", "Adversarial steps per update (default {default}).", min=1),
    adv_optimizer: AdvOptimizer | None = train_option("adv_optimizer", "Perturbation update; rdrop: no adversary, the "
                                                              "dropout-only consistency control (default {default}).",
                                                     ),
    adv_impl: AdvImpl | None = train_option("adv_impl", "fused: encoders once per step | naive: whole model per pass | "
                                                    "auto: naive for reference and rdrop, else fused (default "
                                                    "{default})."),
    eta: float | None = train_option("eta", "Perturbation step size η, used by --step scaled (default {default})."),
    rho1: float | None = train_option("rho1", "First-moment decay ρ1 (default {default})."),
    rho2: float | None = train_option("rho2", "Second-moment decay ρ2 (default {default})."),
    step: AdvStep | None = train_option("step", "literal: the paper's unit step Δ/‖Δ‖_F | scaled: η·Δ/‖Δ‖_F (default "
                                            "{default})."),
    epsilon_ratio: float | None = train_option("epsilon_ratio", "ε-ball radius relative to the clean embedding's "
                                                                "norm, ε_m = r·‖φ_m‖_F per episode (default "
                                                                "{default})."),
    epsilon_ratio_l: float | None = train_option("epsilon_ratio_l", "Ratio for δ_l only (default {default} = "
                                                                    "--epsilon-ratio)."),
    epsilon_ratio_g: float | None = train_option("epsilon_ratio_g", "Ratio for δ_g only (default {default} = "
                                                                    "--epsilon-ratio)."),
    epsilon_ratio_s: float | None = train_option("epsilon_ratio_s", "Ratio for δ_s only (default {default} = "
                                                                    "--epsilon-ratio)."),
    epsilon: float | None = train_option("epsilon", "An absolute ε-ball radius for every modality instead of the "
                                                    "ratios (default {default} = relative)."),
    kl_weight: float | None = train_option("kl_weight", "λ of the symmetric KL (default {default})."),
    epochs: int | None = train_option("epochs", "Epochs (default {default}).", min=1),
    batch_size: int | None = train_option("batch_size", "Episodes per step over all ranks (default {default}).",
                                          min=1),
    lr: float | None = train_option("lr", "Learning rate outside the LM (default {default})."),
    lm_lr: float | None = train_option("lm_lr", "Peak LM learning rate (default {default})."),
    lm_warmup_steps: int | None = train_option("lm_warmup_steps", "LM warm-up steps (default {default}).", min=0),
    lm_decay_steps: int | None = train_option("lm_decay_steps", "LM linear-decay steps (default {default}).", min=0),
    seed: int | None = train_option("seed", "Seed of init, data order and dropout (default {default})."),
    max_steps: int | None = train_option("max_steps", "Stop after N steps in total (default {default} = no limit).",
                                         min=0),
    checkpoint_every: int | None = train_option("checkpoint_every", "Also checkpoint every N steps (default "
                                                                    "{default} = at the end of each epoch).", min=0),
    limit_episodes: int | None = train_option("limit_episodes", "Use only the first N episodes (default {default} "
                                                                "= all).", min=0),
    workers: int | None = train_option("workers", "DataLoader workers per rank (default {default}).", min=0),
    device: TrainDevice | None = train_option("device", "bf16 autocast on cuda (default {default})."),
    progress: bool | None = train_option("progress", "Show a progress bar (default {default}).",
                                         "--progress/--no-progress"),
    config: str | None = typer.Option(None, help="TOML settings file (layout of a run's config.toml)."),
    resume: bool = typer.Option(False, help="Continue RUN from its last checkpoint with its saved config."),
) -> None:
    """Train the HLSM subgoal model with MAT (or a baseline); writes config.toml, metrics.jsonl, checkpoints.

    Precedence: defaults, then --config, then explicit options; with --resume the run's config.toml
    replaces the defaults.
    """
    from alfredmat.model.language import LanguageModelError
    from alfredmat.model.shards import ShardError
    from alfredmat.train import resolve_config, run

    overrides = {TRAIN_FLAGS[k][0]: v for k, v in ctx.params.items() if k in TRAIN_FLAGS and v is not None}
    try:
        cfg = resolve_config(out, overrides, config, resume)
        if not cfg.data.shards:
            fail("--shards is required")
        summary = run(cfg, resume)
    except (ShardError, LanguageModelError, FileExistsError, FileNotFoundError, ValueError) as e:
        fail(str(e))
    if summary["checkpoint"]:
        typer.echo(f"{summary['step']} steps; last checkpoint {summary['checkpoint']}")


@bench_app.command("train", epilog="Example: alfredmat bench train --json")
def bench_train(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    repeats: int = typer.Option(5, min=1, help="Timed rounds of the clean and fused steps (median)."),
    naive_repeats: int = typer.Option(2, min=1, help="Timed repetitions of the naive step."),
    threads: int = typer.Option(0, min=0, help="torch CPU threads (0 = torch's default)."),
) -> None:
    """Time one training step (10-subgoal episode, BERT-base-sized random LM): clean, MAT α=7 fused, naive;
    and the CPU configuration (--lm tiny and --lm minilm, 4 real-sized episodes): clean, MAT α=7 fused."""
    from alfredmat.bench.train import BenchTrainConfig, run

    r = run(BenchTrainConfig(repeats=repeats, naive_repeats=naive_repeats, threads=threads))
    if as_json:
        typer.echo(json.dumps(r))
    else:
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
def bench_gpu(
    out: str | None = typer.Option(None, help="JSON summary (default docs/results/gpu/summary.json; with --dry-run "
                                              "runs/gpu-check-plan.json)."),
    work: str = typer.Option("runs/gpu-check", help="Working directory for data, runs, logs; must be new or empty."),
    alfred_src: str | None = typer.Option(None, help="Directory with unpack.py and the ALFRED archives "
                                                     "(default ../shared/alfred of the checkout)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Plan and validate every step; nothing runs on CUDA."),
    workers: int = typer.Option(8, min=1, help="Preprocessing worker processes."),
) -> None:
    """The CUDA path run for real once: preprocess, train (CUDA bf16 vs CPU fp32), eval, step times, torchrun."""
    from alfredmat.bench.gpu import DEFAULT_ALFRED_SRC, GpuCheckConfig, NoCudaError
    from alfredmat.bench.gpu import run as run_check

    out = out or ("runs/gpu-check-plan.json" if dry_run else "docs/results/gpu/summary.json")
    try:
        s = run_check(GpuCheckConfig(out, work, alfred_src or str(DEFAULT_ALFRED_SRC), dry_run, workers), app)
    except NoCudaError as e:
        fail(str(e), code=FAILED)
    for step in s["steps"]:
        checks = ", ".join(f"{c['name']} {'-' if c['pass'] is None else 'pass' if c['pass'] else 'FAIL'}"
                           for c in step["checks"])
        typer.echo(f"{step['name']} ({step['budget_s']:.0f} s budget, {len(step['actions'])} actions): "
                   f"{step['skip'] or step['status']}; {checks}")
    if s["validation_errors"]:
        fail(f"{len(s['validation_errors'])} problem(s) in the plan, first: {s['validation_errors'][0]} -> {out}",
             code=FAILED)
    typer.echo(f"{'planned and validated' if s['dry_run'] else 'passed' if s['passed'] else 'FAILED'} -> {out}")
    if not s["dry_run"] and not s["passed"]:
        raise typer.Exit(FAILED)


@app.command("eval", epilog="Examples: alfredmat eval --run runs/mat --split unseen --alfred-root ~/alfred | "
                             "alfredmat eval --policy expert --split seen --alfred-root ~/alfred --out runs/expert "
                             "--max-subgoals 3 --dump-states")
def eval_(
    ctx: typer.Context,
    alfred_root: str = typer.Option(EVAL_FLAGS["alfred_root"], help="ALFRED checkout (data/json_2.1.0, data/splits, "
                                                                    "gen/layouts)."),
    split: str = typer.Option(EVAL_FLAGS["split"], help="seen | unseen | train (tests_* have no plans to score)."),
    run: str | None = typer.Option(EVAL_FLAGS["run"], help="Training run directory (policy model)."),
    checkpoint: str | None = typer.Option(EVAL_FLAGS["checkpoint"], help="Checkpoint file or step directory "
                                                                         "(default: the run's last)."),
    out: str | None = typer.Option(EVAL_FLAGS["out"], help="Output directory (default RUN/eval/<split>); reruns "
                                                           "resume."),
    policy: Policy = typer.Option(EVAL_FLAGS["policy"], help="model: a trained run | expert: replay of the "
                                                             "demonstration."),
    limit: int | None = typer.Option(EVAL_FLAGS["limit"], min=0, help="Only the first N episodes of the split (after "
                                                                      "--every)."),
    every: int = typer.Option(EVAL_FLAGS["every"], min=1, help="Every K-th episode of the split: a subset spread over "
                                                               "scenes and tasks."),
    sample: bool = typer.Option(EVAL_FLAGS["sample"], help="Sample type and argument as the reference code does "
                                                           "(seeded)."),
    seed: int = typer.Option(EVAL_FLAGS["seed"], help="Sampling seed."),
    shards: str | None = typer.Option(EVAL_FLAGS["shards"], help="The split's shards for the teacher-forced F1."),
    device: Device = typer.Option(EVAL_FLAGS["device"], help="Where the model runs."),
    max_subgoals: int | None = typer.Option(EVAL_FLAGS["max_subgoals"], min=0, help="Stop each episode after K "
                                                                                    "subgoals."),
    dump_states: bool = typer.Option(EVAL_FLAGS["dump_states"], help="Write final states to "
                                                                     "OUT/states/<task_id>_<repeat_idx>.json."),
    dump_observations: bool = typer.Option(EVAL_FLAGS["dump_observations"],
                                           help="Write the agent's map at every subgoal to "
                                                "OUT/observations/<task_id>_<repeat_idx>.jsonl."),
    expert_nav: ExpertNav = typer.Option(EVAL_FLAGS["expert_nav"],
                                         help="expert: A* to the expert's poses | computed: the world's own poses on "
                                              "the floor plan's lattice | replay: the expert's own steps."),
    inventory: str | None = typer.Option(EVAL_FLAGS["inventory"],
                                         help="Static-object inventory file (default: SHARDS/inventory.json of the "
                                              "run's shards, else the root's, cached)."),
    perception: str = typer.Option(EVAL_FLAGS["perception"],
                                   help="Perception profile of the agent's map: oracle (perfect) | low | medium | "
                                        "high | FILE.toml (docs/evaluation.md); default OUT for a noisy one: "
                                        "RUN/eval-<profile>/<split>."),
    perception_seed: int = typer.Option(EVAL_FLAGS["perception_seed"],
                                        help="Seed of the perception noise (per episode with its trial and repeat "
                                             "index)."),
    subgoals: str | None = typer.Option(None, help="ALFRED's subgoal evaluation instead of whole tasks: all | "
                                                   "TYPE,TYPE (GotoLocation, PickupObject, ...); the expert replays "
                                                   "the plan up to each subgoal, the policy achieves it; default OUT: "
                                                   "RUN/eval/<split>/subgoals."),
    language: str = typer.Option(EVAL_FLAGS["language"],
                                 help="Language profile of the goal instruction the agent reads: original | "
                                      "paraphrase | typos | drop | synonyms | blind | FILE.toml "
                                      "(docs/evaluation.md); default OUT for another: RUN/eval-lang-<profile>/<split>."),
    language_seed: int = typer.Option(EVAL_FLAGS["language_seed"],
                                      help="Seed of the language changes (per episode with its trial and repeat "
                                           "index)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar (on stderr)."),
    workers: int = typer.Option(1, min=0, help="Worker processes sharing the episodes (0 = one per core); "
                                               "the same episodes.jsonl as one process, line for line."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
) -> None:
    """Closed-loop evaluation in the symbolic world: episodes.jsonl, results.json (SR, GC, PLW, F1); with
    --subgoals, subgoal_results.json (ALFRED's sr, sr_plw per subgoal type)."""
    from pathlib import Path

    from alfredmat.alfred.language_profiles import language_dir_name, load_language_profile
    from alfredmat.alfred.perception import eval_dir_name, load_profile
    from alfredmat.alfred.splits import SPLIT_ALIASES, AlfredRootError
    from alfredmat.evaluate.job import EvalConfig
    from alfredmat.evaluate.job import run as run_eval
    from alfredmat.evaluate.metrics import headline
    from alfredmat.evaluate.parallel import default_workers
    from alfredmat.evaluate.records import RunDirError
    from alfredmat.util.progress import progress_bar

    try:
        profile = load_profile(perception)
        wording = load_language_profile(language)
    except ValueError as e:
        fail(str(e))
    if out is None:
        if policy != "model" or run is None:
            fail("--out is required unless --policy model --run RUN is given")
        out = str(Path(run) / language_dir_name(eval_dir_name(profile), wording) / SPLIT_ALIASES.get(split, split)
                  / ("subgoals" if subgoals is not None else ""))
    options = {k: v for k, v in ctx.params.items() if k in EVAL_FLAGS}
    if subgoals is not None:
        if dump_states or dump_observations:
            fail("--subgoals: --dump-states and --dump-observations are for whole tasks only")
        if not wording.is_original:
            fail("--subgoals: --language is for whole tasks only (the subgoal mode reads each episode's own goal)")
        _eval_subgoals(options, out, subgoals, progress, as_json)
        return
    try:
        cfg = EvalConfig(**{**options, "out": out})
        with progress_bar(f"eval {cfg.split}", None, "ep", enabled=progress) as bar:
            res = run_eval(cfg, bar.update, workers=workers or default_workers())
    except (ValueError, FileNotFoundError, AlfredRootError, RunDirError) as e:
        fail(str(e))
    h = headline(res)
    if as_json:
        typer.echo(json.dumps({"out": out, "split": cfg.split, **h, "unreadable": len(res["errors"]),
                               "per_subgoal_f1": res.get("per_subgoal_f1")}))
        return
    typer.echo(f"{h['episodes']} episodes: SR {h['SR']:.4f}, GC {h['GC']:.4f}, PLW-SR {h['PLW_SR']:.4f}, "
               f"PLW-GC {h['PLW_GC']:.4f}; {len(res['errors'])} unreadable -> {out}/results.json")
    if res.get("perception"):
        t = res["perception"]["totals"]
        typer.echo(f"perception {res['perception']['profile']}: {t['missed_fraction']:.1%} of objects in view missed, "
                   f"{t['confused_fraction']:.1%} of detections mislabelled, {t['spurious_per_episode']} false "
                   f"detections per episode, mean depth shift {t['depth_shift_m_mean']} m")
    if res.get("language"):
        w = res["language"]
        kept = f"; {w['kept_own']} kept their own (no other text)" if w["params"]["source"] == "other" else ""
        typer.echo(f"language {w['profile']}: {w['changed']} of {w['episodes']} episodes ({w['changed_fraction']:.1%}) "
                   f"read an instruction other than their own{kept}")
    if res.get("per_subgoal_f1"):
        typer.echo("teacher-forced F1: " + ", ".join(f"{k} {v:.3f}" for k, v in res["per_subgoal_f1"].items()))


def _eval_subgoals(options: dict, out: str, subgoals: str, progress: bool, as_json: bool) -> None:
    """`eval --subgoals`: the subgoal mode's job and its summary."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.evaluate.job import EvalConfig
    from alfredmat.evaluate.records import RunDirError
    from alfredmat.evaluate.subgoals import RESULTS_FILE, run_subgoals
    from alfredmat.sim.subgoal_eval import parse_subgoals
    from alfredmat.util.progress import progress_bar

    try:
        names = parse_subgoals(subgoals)
        cfg = EvalConfig(**{**options, "out": out})
        with progress_bar(f"eval {cfg.split} subgoals", None, "ep", enabled=progress) as bar:
            res = run_subgoals(cfg, names, bar.update)
    except (ValueError, FileNotFoundError, AlfredRootError, RunDirError) as e:
        fail(str(e))
    r = res["results"]
    if as_json:
        typer.echo(json.dumps({"out": out, "split": cfg.split, "results": r, "unreadable": len(res["errors"])}))
        return
    typer.echo(", ".join(f"{t} {v['sr']:.3f} ({v['successes']}/{v['evals']}, PLW {v['sr_plw']:.3f})"
                         for t, v in r.items() if v["evals"]) or "no subgoal of these types in the episodes")
    typer.echo(f"{len(res['errors'])} unreadable -> {out}/{RESULTS_FILE}")


@app.command(epilog="Examples: alfredmat viz --run runs/mat --split unseen --episode trial_T20190908_044113_026049:0 "
                    "--alfred-root ~/alfred --out viz | alfredmat viz --eval runs/mat/eval/valid_unseen --index 12 --out viz | "
                    "alfredmat viz --policy expert --split unseen --index 0 --alfred-root ~/alfred --out viz")
def viz(
    out: str = typer.Option(..., help="Directory for <task_id>_<repeat_idx>.mp4 and .png."),
    episode: str | None = typer.Option(None, help="TASK_ID[:REPEAT]: trial id (or task folder/trial id); REPEAT 0 "
                                                  "unless given."),
    index: int | None = typer.Option(None, min=0, help="The split's N-th episode (oct21.json order) instead."),
    split: str | None = typer.Option(None, help="seen | unseen | train (default unseen, or the --eval's split)."),
    alfred_root: str | None = typer.Option(None, help="ALFRED checkout (default: the --eval's)."),
    run: str | None = typer.Option(None, help="Training run directory (policy model)."),
    checkpoint: str | None = typer.Option(None, help="Checkpoint file or step directory (default: the run's last)."),
    eval_dir: str | None = typer.Option(None, "--eval", help="An `alfredmat eval` output directory: its config.toml "
                                                             "says policy, run, checkpoint, sample, seed; its "
                                                             "episodes.jsonl is checked against."),
    policy: Policy = typer.Option("model", help="model: a trained run | expert: the demonstration."),
    expert_nav: ExpertNav = typer.Option("expert", help="The expert's navigation (see eval --help)."),
    sample: bool = typer.Option(False, help="Sample as `eval --sample` does (seeded)."),
    seed: int = typer.Option(0, help="Sampling seed."),
    device: Device = typer.Option("cpu", help="Where the model runs."),
    fps: int = typer.Option(4, min=1, help="Video frame rate; one frame per low-level step."),
) -> None:
    """Re-run one episode with recording: a video of the agent's map (one frame per step) and a summary PNG.

    The re-run is checked against the episode's line in episodes.jsonl when there is one (--eval DIR, or
    RUN/eval/<split> with the same settings).
    """
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.alfred.trajectory import TrajectoryError
    from alfredmat.evaluate.records import RunDirError
    from alfredmat.viz import VizConfig
    from alfredmat.viz import run as run_viz

    try:
        res = run_viz(VizConfig(out, episode, index, split, alfred_root, policy, run, checkpoint, eval_dir,
                                expert_nav, sample, seed, device, fps))
    except (ValueError, FileNotFoundError, AlfredRootError, RunDirError, TrajectoryError, OSError) as e:
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    r = res["record"]
    typer.echo(f"{r['trial']}:{r['repeat_idx']} {'success' if r['success'] else 'failure'}, GC "
               f"{r['completed_goal_conditions']}/{r['total_goal_conditions']}, {r['path_len']} steps, "
               f"{r['failures']} failures" + ("; equals episodes.jsonl" if res["checked"] else ""))
    typer.echo(f"{res['video']} ({res['frames']} frames at {res['fps']} fps), {res['summary']} "
               f"(episode {res['episode_s']} s, render {res['render_s']} s)")


@bench_app.command("eval", epilog="Examples: alfredmat bench eval --alfred-root ~/alfred --split unseen --json | "
                                   "alfredmat bench eval --alfred-root ~/alfred --run runs/mat --perception oracle,high "
                                   "--every 3")
def bench_eval(
    alfred_root: str = typer.Option(..., help="ALFRED checkout."),
    split: str = typer.Option("unseen", help="seen | unseen | train."),
    run: str | None = typer.Option(None, help="A training run: time the model policy instead of the expert."),
    checkpoint: str | None = typer.Option(None, help="The run's checkpoint to time (default: its last)."),
    perception: str = typer.Option("oracle", help="Comma-separated perception profiles, timed one after the "
                                                  "other (e.g. oracle,high: the ratio to the first is printed)."),
    every: int = typer.Option(1, min=1, help="Every K-th episode of the split only."),
    subgoals: str | None = typer.Option(None, help="Time ALFRED's subgoal mode (all | TYPE,TYPE) against the task "
                                                   "mode on the same episodes: seconds per episode and the ratio."),
    workers: int = typer.Option(0, min=0, help="Worker processes (0 = one per core; 1 = the sequential loop)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Time the evaluation of a whole split in the symbolic world (episodes/s, SR, GC), per perception profile."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.bench.eval import bench_eval as bench
    from alfredmat.evaluate.parallel import default_workers

    if subgoals is not None:
        from alfredmat.evaluate.subgoals import bench_subgoal_mode
        from alfredmat.sim.subgoal_eval import parse_subgoals

        try:
            r = bench_subgoal_mode(alfred_root, split, every, None, run, checkpoint, parse_subgoals(subgoals))
        except (ValueError, FileNotFoundError, AlfredRootError) as e:
            fail(str(e))
        typer.echo(json.dumps(r) if as_json else
                   f"{r['episodes']} episodes ({r['subgoal_evaluations']} subgoal evaluations): task mode "
                   f"{r['task_s_per_episode']} s/episode, subgoal mode {r['subgoal_s_per_episode']} s/episode "
                   f"({r['ratio']}x; {r['subgoal_s_per_evaluation']} s per subgoal evaluation)")
        return
    try:
        r = bench(alfred_root, split, run_dir=run, perception=split_list(perception), every=every,
                  checkpoint=checkpoint, workers=workers or default_workers())
    except (ValueError, FileNotFoundError, AlfredRootError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps(r))
    else:
        for p in r.get("profiles", {r["perception"]: r}).values():
            typer.echo(f"{p['perception']}: {p['episodes']} episodes in {p['seconds']} s = {p['episodes_per_s']} ep/s "
                       f"({p['seconds_ratio']}x the first); SR {p['SR']:.4f}, GC {p['GC']:.4f}, "
                       f"PLW-SR {p['PLW_SR']:.4f}")


@app.command(epilog="Examples: alfredmat grid --out runs/table3 --preset paper-table3 --seeds 0,1,2 "
                    "--shards shards --alfred-root ~/alfred --train-args '--lm tiny --epochs 1' --jobs 2 | "
                    "alfredmat grid --out runs/table3 --preset paper-table3 --seeds 0,1,2 --shards shards "
                    "--alfred-root ~/alfred --train-args '--device cuda --checkpoint-every 5000' "
                    "--eval-args '--device cuda' --launcher submitit --slurm-partition gpu --gpus-per-cell 1 "
                    "--cpus-per-cell 8 --mem-gb 32 --timeout-min 1440 --slurm-option qos=normal "
                    "(rerun it to see the jobs' states and resubmit failed cells)")
def grid(
    out: str = typer.Option(..., help="Grid directory; cells go to OUT/cells/<name>/."),
    shards: str = typer.Option(..., help="Shards directory of `alfredmat preprocess`."),
    alfred_root: str = typer.Option(..., help="ALFRED root, for the evaluations."),
    preset: str | None = typer.Option(None, help="paper-table3, paper-alpha or paper-epsilon (the ε-ratio calibration)."),
    spec: str | None = typer.Option(None, help="A grid spec TOML (\\[grid], \\[train] args, \\[eval] args)."),
    perturb: list[str] = typer.Option([], help="A perturbation set (l,g,s subset or none); repeat the option."),
    alpha: str = typer.Option("7", help="Comma-separated alphas."),
    adv_optimizer: str = typer.Option("mat", help="Comma-separated optimisers: mat, villa, reference, rdrop."),
    seeds: str = typer.Option("0", help="Comma-separated seeds."),
    step: str = typer.Option("literal", help="Comma-separated MAT steps: literal (the paper's unit step, the "
                                             "default), scaled (η × unit direction); crossed with every cell."),
    eval_perception: str = typer.Option("oracle", help="Comma-separated perception profiles every cell is evaluated "
                                                       "under (oracle, low, medium, high, FILE.toml): "
                                                       "RUN/eval-<profile>/; no retraining."),
    eval_subgoals: str | None = typer.Option(None, help="Also ALFRED's subgoal evaluation of every cell on both "
                                                        "folds (all | TYPE,TYPE): RUN/eval/<split>/subgoals/, the "
                                                        "report's closed-loop column."),
    eval_language: str = typer.Option("original", help="Comma-separated language profiles every cell is evaluated "
                                                       "under (original, paraphrase, typos, drop, synonyms, blind, "
                                                       "FILE.toml): RUN/eval-lang-<profile>/; no retraining."),
    jobs: int = typer.Option(1, help="Cells run in parallel; the cores are shared out between them "
                                     "(--launcher local)."),
    train_args: str = typer.Option("", help="Extra `alfredmat train` options, quoted."),
    eval_args: str = typer.Option("", help="Extra `alfredmat eval` options, quoted."),
    dry_run: bool = typer.Option(False, help="Print every cell's commands and states; run nothing."),
    launcher: Launcher = typer.Option("local",
                                 help="local: cells run here, --jobs at a time | submitit: one scheduler job per "
                                      "cell (needs alfredmat\\[cluster]); returns once submitted."),
    cluster: Cluster | None = typer.Option(None,
                                       help="submitit: slurm (default) | local (jobs as local processes)."),
    slurm_partition: str | None = typer.Option(None, help="submitit: SLURM partition."),
    gpus_per_cell: int | None = typer.Option(None, help="submitit: GPUs per cell job (default 1)."),
    cpus_per_cell: int | None = typer.Option(None, help="submitit: CPU cores per cell job (default 8)."),
    mem_gb: float | None = typer.Option(None, help="submitit: memory per cell job in GB (default 32)."),
    timeout_min: int | None = typer.Option(None, help="submitit: time limit per job in minutes (default 1440); "
                                                      "a cell that hits it is requeued and resumes."),
    slurm_array_parallelism: int | None = typer.Option(None, help="submitit: cell jobs running at once "
                                                                  "(default 64)."),
    slurm_option: list[str] = typer.Option([], help="submitit: KEY=VALUE, a further submitit `slurm_KEY` "
                                                    "parameter or sbatch flag (e.g. qos=high, account=lab, "
                                                    "constraint=a100); repeat the option."),
    wait: bool = typer.Option(False, help="submitit: stay until every job has ended (tests, --cluster local)."),
) -> None:
    """Train and evaluate every cell of an ablation grid (perturbation sets x alpha x optimiser x seeds).

    Finished cells are kept on a rerun, half-trained ones resume, failing ones are recorded. With
    --launcher submitit each cell is one job (train, then eval on both folds) that resumes from its own
    checkpoint when preempted or timed out; a rerun shows the jobs' states (queued / running / finished /
    failed with the log's last line) and submits only the missing and failed cells.
    """
    import shlex

    from alfredmat.grid import PRESETS, GridConfig, cells_from_axes, check_cells, integers, read_spec, run_grid

    cluster_opts = {"cluster": cluster, "partition": slurm_partition, "gpus_per_cell": gpus_per_cell,
                    "cpus_per_cell": cpus_per_cell, "mem_gb": mem_gb, "timeout_min": timeout_min,
                    "array_parallelism": slurm_array_parallelism}
    if launcher == "local":
        given = [k for k, v in cluster_opts.items() if v is not None] + (["slurm_option"] if slurm_option else [])
        given += ["wait"] if wait else []
        if given:
            fail(f"--{given[0].replace('_', '-')} is an option of --launcher submitit")
    elif jobs != 1:
        fail("--jobs is an option of --launcher local (the scheduler runs the cell jobs)")
    if any(not p.strip() for p in perturb):
        fail("--perturb '': empty; give any of l, g, s (e.g. l,g,s), or none for no perturbation")
    try:
        extra = read_spec(spec) if spec else {}
        cells = list(extra.get("cells", []))
        if preset:
            if preset not in PRESETS:
                raise ValueError(f"unknown preset {preset!r} (choose from {', '.join(PRESETS)})")
            cells += PRESETS[preset]
        if perturb:
            cells += cells_from_axes(perturb, list(integers(split_list(alpha), "--alpha")),
                                     list(split_list(adv_optimizer)))
        cfg = GridConfig(out, shards, alfred_root, cells, extra.get("seeds") or integers(split_list(seeds), "--seeds"),
                         jobs, tuple(extra.get("train_args", ())) + tuple(shlex.split(train_args)),
                         tuple(extra.get("eval_args", ())) + tuple(shlex.split(eval_args)), dry_run,
                         steps=extra.get("steps") or tuple(split_list(step)),
                         eval_perception=extra.get("eval_perception") or split_list(eval_perception),
                         eval_subgoals=extra.get("eval_subgoals") or eval_subgoals,
                         eval_language=extra.get("eval_language") or split_list(eval_language))
        check_cells(cfg)  # every cell as train would read it, before anything runs (or is written)
        if launcher == "submitit":
            _grid_submitit(cfg, cluster_opts, slurm_option, wait)
            return
        results = run_grid(cfg)
    except ValueError as e:
        fail(str(e))
    if dry_run:
        states = [v for v in results.values()]
        typer.echo(f"dry run, {len(results)} cells: " + ", ".join(f"{states.count(v)} {v}" for v in dict.fromkeys(states)))
        return
    failed = [k for k, v in results.items() if v == "failed"]
    typer.echo(f"{len(results) - len(failed)} cells done, {len(failed)} failed" + (f": {', '.join(failed)}" if failed else ""))
    if failed:
        raise typer.Exit(FAILED)


def _grid_submitit(cfg, cluster_opts: dict, slurm_option: list[str], wait: bool) -> None:
    """`grid --launcher submitit`: submit, print every cell's state; exit 1 if --wait ends with failures."""
    import subprocess

    try:
        from alfredmat.grid.scheduler import SubmititConfig, parse_slurm_options, submit_grid
    except ModuleNotFoundError as e:
        if e.name != "submitit":
            raise
        fail("--launcher submitit needs submitit: pip install 'alfredmat[cluster]'")
    scfg = SubmititConfig(**{k: v for k, v in cluster_opts.items() if v is not None},
                          slurm_options=parse_slurm_options(slurm_option), wait=wait)
    try:
        statuses = submit_grid(cfg, scfg, echo=typer.echo)
    except (subprocess.CalledProcessError, RuntimeError, NameError) as e:  # sbatch refused, no SLURM here
        fail(f"submission failed: {str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}", code=FAILED)
    for st in statuses:
        typer.echo(f"{st.name}  {st.state}" + (f"  job {st.job_id}" if st.job_id else "")
                   + (f"  {st.detail}" if st.detail else ""))
    counts = {k: sum(s.state == k for s in statuses)
              for k in ("finished", "running", "queued", "failed", "unknown", "missing")}
    typer.echo(", ".join(f"{v} {k}" for k, v in counts.items() if v) or "no cells")
    if wait and counts["failed"]:
        raise typer.Exit(FAILED)


@app.command(epilog="Example: alfredmat curve --run runs/regime/hlsm-s0 --alfred-root ~/alfred --workers 2")
def curve(
    run: str = typer.Option(..., help="Training run directory; every checkpoint in RUN/checkpoints/ is evaluated."),
    alfred_root: str = typer.Option(..., help="ALFRED checkout the evaluations score against."),
    fit_episodes: int = typer.Option(2000, min=0, help="Training annotations scored teacher-forced (the fit)."),
    every: int = typer.Option(1, min=1, help="Every K-th episode of each validation fold (1 = whole folds)."),
    workers: int = typer.Option(1, min=1, help="Evaluation worker processes."),
    device: Device = typer.Option("cpu", help="Where the model runs."),
) -> None:
    """A learning curve: each checkpoint on both validation folds and on the training subset; resumes.
    Writes RUN/curve/curve.csv and curve.png (docs/evaluation.md, "Learning curves")."""
    from alfredmat.evaluate.curve import CurveConfig
    from alfredmat.evaluate.curve import run as run_curve

    try:
        rows = run_curve(CurveConfig(run, alfred_root, fit_episodes, every, workers, device), progress=log.info)
    except (ValueError, FileNotFoundError) as e:
        fail(str(e))
    for r in rows:
        typer.echo(f"step {r['step']} (epoch {r['epoch']}): SR seen {100 * r['valid_seen_sr']:.1f} unseen "
                   f"{100 * r['valid_unseen_sr']:.1f}" + (f", fit type acc {r['fit_type_acc']:.3f}" if "fit_type_acc" in r else ""))
    typer.echo(f"-> {run}/curve/curve.csv")


@app.command(epilog="Example: alfredmat demo --out demo")
def demo(
    out: str = typer.Option("demo", help="Directory for the generated data, runs and report."),
    epochs: int = typer.Option(2, min=1, help="Training epochs per model (DemoConfig.epochs)."),
    seed: int = typer.Option(0, help="Seed of the generated data and of training."),
) -> None:
    """The whole job in a few minutes on a generated mini-ALFRED: synth, preprocess, train, eval, report."""
    from alfredmat.demo import DemoConfig
    from alfredmat.demo import run as run_demo

    try:
        res = run_demo(DemoConfig(out=out, epochs=epochs, seed=seed), log=log.info)
    except ValueError as e:
        fail(str(e))
    typer.echo(res["table"])
    typer.echo("report: " + ", ".join(res["files"]))
    typer.echo(f"demo finished in {res['seconds']} s")


def main() -> None:
    """Entry point for `python -m alfredmat`."""
    app()
