"""The `alfredmat` command line: each command turns options into a config and calls one job function."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict
from typing import NoReturn, Optional

import typer

app = typer.Typer(
    name="alfredmat",
    help="MAT for ALFRED without the simulator: preprocess, train, eval, grid, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks: speed and size figures measured in one run.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


def fail(message: str, code: int = 2) -> NoReturn:
    """Print a one-line error and exit: bad options and bad input never show a traceback."""
    typer.echo(f"Error: {message}", err=True)
    raise typer.Exit(code)


def split_list(value: str) -> tuple[str, ...]:
    """'a,b,c' → ('a', 'b', 'c')."""
    return tuple(v.strip() for v in value.split(",") if v.strip())


@app.command(epilog="Example: alfredmat preprocess --alfred-root ~/alfred --out shards --splits valid_seen,valid_unseen")
def preprocess(
    alfred_root: str = typer.Option(..., help="ALFRED checkout (data/json_2.1.0, data/splits, gen/layouts)."),
    out: str = typer.Option(..., help="Output directory; one sub-directory of shards per split."),
    splits: str = typer.Option("train,valid_seen,valid_unseen", help="Comma-separated splits."),
    workers: int = typer.Option(os.cpu_count() or 1, help="Worker processes."),
    strict: bool = typer.Option(False, help="Exit 1 if any trajectory is rejected."),
    chunk_size: int = typer.Option(256, help="Trajectories per shard file."),
) -> None:
    """Expert demos -> Parquet shards (trajectories, annotations, subgoals with states and 3-D masks).

    Resumable: rerun the same command after an interruption and finished shards are kept.
    """
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.preprocess.run import PreprocessConfig, run

    try:
        cfg = PreprocessConfig(alfred_root, out, split_list(splits), workers, strict, chunk_size)
        reports = run(cfg)
    except (ValueError, AlfredRootError) as e:
        fail(str(e))
    for r in reports:
        typer.echo(f"{r.split}: {r.counts['trajectories']} trajectories, {r.counts['annotations']} annotations, "
                   f"{r.counts['subgoals']} subgoals, {len(r.rejected)} rejected ({r.seconds:.1f} s)")
    rejected = sum(len(r.rejected) for r in reports)
    if strict and rejected:
        fail(f"{rejected} trajectories rejected (--strict); see manifest.json", code=1)


@bench_app.command("preprocess", epilog="Example: alfredmat bench preprocess --alfred-root ~/alfred --json")
def bench_preprocess(
    alfred_root: str = typer.Option(..., help="ALFRED checkout."),
    splits: str = typer.Option("train,valid_seen,valid_unseen", help="Comma-separated splits."),
    workers: int = typer.Option(os.cpu_count() or 1, help="Worker processes."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Time preprocessing from scratch: trajectories/s and output MB."""
    from alfredmat.alfred.splits import AlfredRootError
    from alfredmat.bench_preprocess import bench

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
) -> None:
    """The paper's tables (Table 3 and 4 analogs, SR per task type) and the SR-vs-alpha plot."""
    from alfredmat.report import ReportError, write_report

    try:
        files = write_report(run_dirs, out, split_list(format))
    except ReportError as e:
        fail(str(e))
    for f in files:
        typer.echo(str(f))


def main() -> None:
    """Entry point for `python -m alfredmat`."""
    app()
