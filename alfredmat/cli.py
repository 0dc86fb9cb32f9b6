"""The `alfredmat` command line: each command turns options into a config and calls one job function.

The options of a command are generated from its job's config dataclass (alfredmat/cli_options.py): the
fields' types, defaults and comments are the options' choices, defaults and help, so nothing here restates
them. What a command adds itself is how it runs and reports (--json, --progress, --workers), never a
setting of the job; where its output goes unless told is the job's rule (e.g. evaluate.config.default_out).
"""

from __future__ import annotations

import json
import signal
from typing import Any

import typer

from alfredmat.cli_bench import bench_app
from alfredmat.cli_errors import FAILED, OneLineErrors, fail
from alfredmat.cli_options import config_options, options, split_list
from alfredmat.demo import DemoConfig
from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.curve import CurveConfig
from alfredmat.grid.config import GridCommand
from alfredmat.preprocess.config import PreprocessConfig
from alfredmat.synth.config import SynthConfig
from alfredmat.train.config import TrainConfig
from alfredmat.util.log import get_logger
from alfredmat.viz_config import VizConfig

log = get_logger(__name__)

app = typer.Typer(
    name="alfredmat",
    help="MAT for ALFRED without the simulator: preprocess, train, eval, grid, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=OneLineErrors,
)
app.add_typer(bench_app, name="bench")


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


@app.command(epilog="Example: alfredmat preprocess --alfred-root ~/alfred --out shards --splits valid_seen,valid_unseen")
@config_options(options(PreprocessConfig))
def preprocess(as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
               **settings: Any) -> None:
    """Expert demos -> Parquet shards (trajectories, annotations, subgoals with states and 3-D masks).

    The maps are the symbolic world's replay of the expert's own steps (the same code as `eval`).
    Resumable: rerun the same command after an interruption and finished shards are kept.
    """
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.preprocess.run import run

    try:
        cfg = PreprocessConfig(**settings)
        reports = run(cfg)
    except (ValueError, AlfredRootError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps({"out": cfg.out, "splits": [{"split": r.split, "counts": r.counts, "rejected": len(r.rejected),
                                                           "seconds": round(r.seconds, 1)} for r in reports]}))
    for r in [] if as_json else reports:
        typer.echo(f"{r.split}: {r.counts['trajectories']} trajectories, {r.counts['annotations']} annotations, "
                   f"{r.counts['subgoals']} subgoals, {len(r.rejected)} rejected ({r.seconds:.1f} s)")
    rejected = sum(len(r.rejected) for r in reports)
    if cfg.strict and rejected:
        fail(f"{rejected} trajectories rejected (--strict); see manifest.json", code=FAILED)


@app.command(epilog="Example: alfredmat synth --out synth_alfred --scenes 8 --episodes-per-scene 6 --seed 0")
@config_options(options(SynthConfig))
def synth(**settings: Any) -> None:
    """Generate a procedural mini-ALFRED (rooms, expert demos of all 7 task types) in ALFRED's format."""
    from alfredmat.synth.writer import run

    try:
        summary = run(SynthConfig(**settings))
    except (ValueError, FileExistsError) as e:
        fail(str(e))
    counts = ", ".join(f"{k} {v}" for k, v in summary["trajectories"].items())
    typer.echo(f"{settings['out']}: {counts} trajectories ({summary['seconds']:.1f} s)")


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


@app.command(epilog="Examples: alfredmat train --shards shards/train --out runs/mat --lm tiny --perturb l,g,s --alpha 7 | "
                    "alfredmat train --shards shards/train --out runs/hlsm --perturb none | "
                    "torchrun --nproc_per_node 2 -m alfredmat train --shards shards/train --out runs/ddp --lm tiny --batch-size 2")
@config_options(options(TrainConfig, unset_is_none=True))
def train(config: str | None = typer.Option(None, help="TOML settings file (layout of a run's config.toml)."),
          resume: bool = typer.Option(False, help="Continue RUN from its last checkpoint with its saved config."),
          **settings: Any) -> None:
    """Train the HLSM subgoal model with MAT (or a baseline); writes config.toml, metrics.jsonl, checkpoints.

    Precedence: defaults, then --config, then explicit options; with --resume the run's config.toml
    replaces the defaults.
    """
    from alfredmat.model.language import LanguageModelError
    from alfredmat.model.shards import ShardError
    from alfredmat.train import resolve_config, run

    out = settings.pop("out")
    try:
        cfg = resolve_config(out, {k: v for k, v in settings.items() if v is not None}, config, resume)
        if not cfg.data.shards:
            fail("--shards is required")
        summary = run(cfg, resume)
    except (ShardError, LanguageModelError, FileExistsError, FileNotFoundError, ValueError) as e:
        fail(str(e))
    if summary["stopped_by"]:
        typer.echo(f"alfredmat train: stopped by {summary['stopped_by']} after step {summary['step']}; checkpoint "
                   f"{summary['checkpoint']}; continue with: alfredmat train --out {out} --resume", err=True)
        raise typer.Exit(128 + int(getattr(signal, summary["stopped_by"])))
    if summary["checkpoint"]:
        typer.echo(f"{summary['step']} steps; last checkpoint {summary['checkpoint']}")


@app.command("eval", epilog="Examples: alfredmat eval --run runs/mat --split unseen --alfred-root ~/alfred | "
                             "alfredmat eval --policy expert --split seen --alfred-root ~/alfred --out runs/expert "
                             "--max-subgoals 3 --dump-states")
@config_options(options(EvalConfig))
def eval_(
    subgoals: str | None = typer.Option(None, help="ALFRED's subgoal evaluation instead of whole tasks: all | "
                                                   "TYPE,TYPE (GotoLocation, PickupObject, ...); the expert replays "
                                                   "the plan up to each subgoal, the policy achieves it; default OUT: "
                                                   "RUN/eval/<split>/subgoals."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar (on stderr)."),
    workers: int = typer.Option(1, min=0, help="Worker processes sharing the episodes (0 = one per core); "
                                               "the same episodes.jsonl as one process, line for line."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
    **settings: Any,
) -> None:
    """Closed-loop evaluation in the symbolic world: episodes.jsonl, results.json (SR, GC, PLW, F1); with
    --subgoals, subgoal_results.json (ALFRED's sr, sr_plw per subgoal type)."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.evaluate.config import check_subgoal_mode, default_out
    from alfredmat.evaluate.job import run as run_eval
    from alfredmat.evaluate.metrics import headline
    from alfredmat.evaluate.parallel import default_workers
    from alfredmat.evaluate.records import RunDirError
    from alfredmat.util.progress import progress_bar

    try:
        out = settings["out"] or default_out(settings["run"], settings["split"], settings["policy"],
                                             settings["perception"], settings["language"], subgoals is not None)
        cfg = EvalConfig(**{**settings, "out": out})
        if subgoals is not None:
            check_subgoal_mode(cfg)
    except ValueError as e:
        fail(str(e))
    if subgoals is not None:
        return _eval_subgoals(cfg, subgoals, progress, as_json)
    try:
        with progress_bar(f"eval {cfg.split}", None, "ep", enabled=progress) as bar:
            res = run_eval(cfg, bar.update, workers=workers or default_workers())
    except (ValueError, FileNotFoundError, AlfredRootError, RunDirError) as e:
        fail(str(e))
    if as_json:
        typer.echo(json.dumps({"out": out, "split": cfg.split, **headline(res), "unreadable": len(res["errors"]),
                               "per_subgoal_f1": res.get("per_subgoal_f1")}))
        return
    _eval_summary(res, out)


def _eval_summary(res: dict, out: str) -> None:
    """`eval`'s lines on stdout: the headline metrics, then what the perception and language profiles did."""
    from alfredmat.evaluate.metrics import headline

    h = headline(res)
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


def _eval_subgoals(cfg: EvalConfig, subgoals: str, progress: bool, as_json: bool) -> None:
    """`eval --subgoals`: the subgoal mode's job and its summary."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.evaluate.records import RunDirError
    from alfredmat.evaluate.subgoals import RESULTS_FILE, run_subgoals
    from alfredmat.sim.subgoal_eval import parse_subgoals
    from alfredmat.util.progress import progress_bar

    try:
        names = parse_subgoals(subgoals)
        with progress_bar(f"eval {cfg.split} subgoals", None, "ep", enabled=progress) as bar:
            res = run_subgoals(cfg, names, bar.update)
    except (ValueError, FileNotFoundError, AlfredRootError, RunDirError) as e:
        fail(str(e))
    r = res["results"]
    if as_json:
        typer.echo(json.dumps({"out": cfg.out, "split": cfg.split, "results": r, "unreadable": len(res["errors"])}))
        return
    typer.echo(", ".join(f"{t} {v['sr']:.3f} ({v['successes']}/{v['evals']}, PLW {v['sr_plw']:.3f})"
                         for t, v in r.items() if v["evals"]) or "no subgoal of these types in the episodes")
    typer.echo(f"{len(res['errors'])} unreadable -> {cfg.out}/{RESULTS_FILE}")


@app.command(epilog="Examples: alfredmat viz --run runs/mat --split unseen --episode trial_T20190908_044113_026049:0 "
                    "--alfred-root ~/alfred --out viz | alfredmat viz --eval runs/mat/eval/valid_unseen --index 12 --out viz | "
                    "alfredmat viz --policy expert --split unseen --index 0 --alfred-root ~/alfred --out viz")
@config_options(options(VizConfig))
def viz(**settings: Any) -> None:
    """Re-run one episode with recording: a video of the agent's map (one frame per step) and a summary PNG.

    The re-run is checked against the episode's line in episodes.jsonl when there is one (--eval DIR, or
    RUN/eval/<split> with the same settings).
    """
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.alfred.trajectory import TrajectoryError
    from alfredmat.evaluate.records import RunDirError
    from alfredmat.viz import run as run_viz

    try:
        res = run_viz(VizConfig(**settings))
    except (ValueError, FileNotFoundError, AlfredRootError, RunDirError, TrajectoryError, OSError) as e:
        fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
    r = res["record"]
    typer.echo(f"{r['trial']}:{r['repeat_idx']} {'success' if r['success'] else 'failure'}, GC "
               f"{r['completed_goal_conditions']}/{r['total_goal_conditions']}, {r['path_len']} steps, "
               f"{r['failures']} failures" + ("; equals episodes.jsonl" if res["checked"] else ""))
    typer.echo(f"{res['video']} ({res['frames']} frames at {res['fps']} fps), {res['summary']} "
               f"(episode {res['episode_s']} s, render {res['render_s']} s)")


@app.command(epilog="Examples: alfredmat grid --out runs/table3 --preset paper-table3 --seeds 0,1,2 "
                    "--shards shards --alfred-root ~/alfred --train-args '--lm tiny --epochs 1' --jobs 2 | "
                    "alfredmat grid --out runs/table3 --preset paper-table3 --seeds 0,1,2 --shards shards "
                    "--alfred-root ~/alfred --train-args '--device cuda --checkpoint-every 5000' "
                    "--eval-args '--device cuda' --launcher submitit --slurm-partition gpu --gpus-per-cell 1 "
                    "--cpus-per-cell 8 --mem-gb 32 --timeout-min 1440 --slurm-option qos=normal "
                    "(rerun it to see the jobs' states and resubmit failed cells)")
@config_options(options(GridCommand))
def grid(**settings: Any) -> None:
    """Train and evaluate every cell of an ablation grid (perturbation sets x alpha x optimiser x seeds).

    Finished cells are kept on a rerun, half-trained ones resume, failing ones are recorded. With
    --launcher submitit each cell is one job (train, then eval on both folds) that resumes from its own
    checkpoint when preempted or timed out; a rerun shows the jobs' states (queued / running / finished /
    failed with the log's last line) and submits only the missing and failed cells.
    """
    from alfredmat.grid.cells import check_cells, grid_config
    from alfredmat.grid.local import run_grid
    from alfredmat.util.interrupt import stop_requests

    cmd = GridCommand(**settings)
    try:
        cmd.check_launcher()
        cfg = grid_config(cmd)
        check_cells(cfg)  # every cell as train would read it, before anything runs (or is written)
        if cmd.launcher == "submitit":
            return _grid_submitit(cfg, cmd)
        with stop_requests() as stop:
            results = run_grid(cfg, stop)
    except ValueError as e:
        fail(str(e))
    states = list(results.values())
    if cmd.dry_run:
        typer.echo(f"dry run, {len(results)} cells: " + ", ".join(f"{states.count(v)} {v}" for v in dict.fromkeys(states)))
        return
    failed = [k for k, v in results.items() if v == "failed"]
    typer.echo(", ".join(f"{states.count(v)} {v}" for v in dict.fromkeys(states))
               + (f"; failed: {', '.join(failed)}" if failed else "")
               + (f"; stopped by {stop.name}: rerun the same command to continue" if stop.signal is not None else ""))
    if failed:
        raise typer.Exit(FAILED)
    if stop.signal is not None:
        raise typer.Exit(128 + stop.signal)


def _grid_submitit(cfg: Any, cmd: GridCommand) -> None:
    """`grid --launcher submitit`: submit, print every cell's state; exit 1 if --wait ends with failures."""
    import subprocess

    try:
        from alfredmat.grid.scheduler import submit_grid
    except ModuleNotFoundError as e:
        if e.name != "submitit":
            raise
        fail("--launcher submitit needs submitit: pip install 'alfredmat[cluster]'")
    try:
        statuses = submit_grid(cfg, cmd.submitit(), echo=typer.echo)
    except (subprocess.CalledProcessError, RuntimeError, NameError) as e:  # sbatch refused, no SLURM here
        fail(f"submission failed: {str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}", code=FAILED)
    for st in statuses:
        typer.echo(f"{st.name}  {st.state}" + (f"  job {st.job_id}" if st.job_id else "")
                   + (f"  {st.detail}" if st.detail else ""))
    counts = {k: sum(s.state == k for s in statuses)
              for k in ("finished", "running", "queued", "failed", "unknown", "missing")}
    typer.echo(", ".join(f"{v} {k}" for k, v in counts.items() if v) or "no cells")
    if cmd.wait and counts["failed"]:
        raise typer.Exit(FAILED)


@app.command(epilog="Example: alfredmat curve --run runs/regime/hlsm-s0 --alfred-root ~/alfred --workers 2")
@config_options(options(CurveConfig))
def curve(**settings: Any) -> None:
    """A learning curve: each checkpoint on both validation folds and on the training subset; resumes.
    Writes RUN/curve/curve.csv and curve.png (docs/evaluation.md, "Learning curves")."""
    from alfredmat.evaluate.curve import run as run_curve

    try:
        rows = run_curve(CurveConfig(**settings), progress=log.info)
    except (ValueError, FileNotFoundError) as e:
        fail(str(e))
    for r in rows:
        typer.echo(f"step {r['step']} (epoch {r['epoch']}): SR seen {100 * r['valid_seen_sr']:.1f} unseen "
                   f"{100 * r['valid_unseen_sr']:.1f}" + (f", fit type acc {r['fit_type_acc']:.3f}" if "fit_type_acc" in r else ""))
    typer.echo(f"-> {settings['run']}/curve/curve.csv")


@app.command(epilog="Example: alfredmat demo --out demo")
@config_options(options(DemoConfig))
def demo(**settings: Any) -> None:
    """The whole job in a few minutes on a generated mini-ALFRED: synth, preprocess, train, eval, report."""
    from alfredmat.demo import run as run_demo

    try:
        res = run_demo(DemoConfig(**settings), log=log.info)
    except ValueError as e:
        fail(str(e))
    typer.echo(res["table"])
    typer.echo("report: " + ", ".join(res["files"]))
    typer.echo(f"demo finished in {res['seconds']} s")


def main() -> None:
    """Entry point for `python -m alfredmat`."""
    app()
