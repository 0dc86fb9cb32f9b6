"""The `alfredmat` command line: each command turns options into a config and calls one job function."""

from __future__ import annotations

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


def main() -> None:
    """Entry point for `python -m alfredmat`."""
    app()
