"""The command line: every config field has an option (or is marked config-only) and a comment, --help
shows the fields' choices and defaults, --version, --help keeps its bracketed words, one exit code per kind
of error, results on stdout and bars on stderr, --json, and grid's checks before anything runs."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import fields, is_dataclass
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from alfredmat.bench.config import BenchEvalConfig, BenchPreprocessConfig, BenchTrainConfig, GpuCheckConfig
from alfredmat.cli import app
from alfredmat.cli_options import field_type
from alfredmat.demo import DemoConfig
from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.curve import CurveConfig
from alfredmat.grid.config import GridCommand
from alfredmat.preprocess.config import PreprocessConfig
from alfredmat.synth.config import SynthConfig
from alfredmat.train.config import TrainConfig
from alfredmat.util.options import field_docs, flag_of
from alfredmat.viz_config import VizConfig

CONFIGS = {"preprocess": PreprocessConfig, "synth": SynthConfig, "train": TrainConfig, "eval": EvalConfig,
           "viz": VizConfig, "grid": GridCommand, "curve": CurveConfig, "demo": DemoConfig,
           "bench preprocess": BenchPreprocessConfig, "bench train": BenchTrainConfig, "bench gpu": GpuCheckConfig,
           "bench eval": BenchEvalConfig}


def _command(name: str):
    cmd = typer.main.get_command(app)
    for part in name.split():
        cmd = cmd.commands[part]
    return cmd


def _fields(cls: type, prefix: str = "", config_only: bool = False):
    """(dotted name, option name or None when config-only) of every leaf field, through the sections."""
    for f in fields(cls):
        fl = flag_of(f)
        off = config_only or fl.config_only
        t = None if off else field_type(cls, f)  # a config-only field's type may be for type checkers only
        if is_dataclass(t):
            for name, opt in _fields(t, f"{prefix}{f.name}.", off):
                yield name, None if fl.only is not None and name.removeprefix(f"{prefix}{f.name}.") not in fl.only else opt
        else:
            yield prefix + f.name, None if off else (fl.name or f.name)


@pytest.mark.parametrize("command", sorted(CONFIGS))
def test_every_config_field_has_an_option_or_is_config_only(command) -> None:
    params = {p.name for p in _command(command).params}
    missing = [name for name, opt in _fields(CONFIGS[command]) if opt is not None and opt not in params]
    assert missing == []


@pytest.mark.parametrize("command", sorted(CONFIGS))
def test_every_config_field_has_a_comment(command) -> None:
    def undocumented(cls: type, prefix: str = "") -> list[str]:
        docs = field_docs(cls)
        out = [prefix + f.name for f in fields(cls) if f.name not in docs]
        for f in fields(cls):
            try:
                t = field_type(cls, f)
            except NameError:  # a type imported for type checkers only (a config-only field's)
                t = None
            if is_dataclass(t):
                out += undocumented(t, f"{prefix}{f.name}.")
        return out
    assert undocumented(CONFIGS[command]) == []


def test_train_help_shows_the_choices_and_the_configs_defaults() -> None:
    """train's options default to None (so that --config and --resume apply), yet --help shows the real ones."""
    out = CliRunner().invoke(app, ["train", "--help"], env={"COLUMNS": "250"}).output
    assert "mat|villa|reference|rdrop" in out and "literal|scaled" in out and "auto|cpu|cuda" in out
    assert "[default: (5e-5)]" in out and "[default: (--lm-trainable)]" in out and "[default: (0.03)]" in out


def test_version() -> None:
    from importlib.metadata import version

    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"alfredmat {version('alfredmat')}"


def test_help_keeps_bracketed_words() -> None:
    """Help is rich markup: a literal [word] must be written \\[word], or it vanishes from --help."""
    group = typer.main.get_command(app)
    commands = {**group.commands, **{f"bench {k}": v for k, v in group.commands["bench"].commands.items()}}
    for name, command in commands.items():
        for p in getattr(command, "params", []):
            text = getattr(p, "help", None) or ""
            assert not re.search(r"(?<!\\)\[[a-z#/@][^\[]*?\]", text), (name, p.name, text)  # rich's tag syntax
    for args, words in ((["train", "--help"], ["alfredmat[minilm]"]), (["grid", "--help"],
                        ["[grid], [train] args, [eval] args", "alfredmat[cluster]"])):
        out = CliRunner().invoke(app, args, env={"COLUMNS": "250"}).output
        for w in words:
            assert w in out, (args, w)


def _one_line_error(res, code: int) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == code and len(lines) == 1 and lines[0].startswith("Error: "), (res.exit_code, res.stderr)


def test_a_bad_path_exits_2_in_every_command(tmp_path) -> None:
    bad = str(tmp_path / "missing")
    runner = CliRunner()
    for args in (["preprocess", "--alfred-root", bad, "--out", str(tmp_path / "p")],
                 ["train", "--shards", bad, "--out", str(tmp_path / "r"), "--lm", "tiny"],
                 ["train", "--shards", bad, "--out", str(tmp_path / "r"), "--config", bad],
                 ["eval", "--policy", "expert", "--alfred-root", bad, "--out", str(tmp_path / "e")],
                 ["report", bad, "--out", str(tmp_path / "rep")],
                 ["viz", "--eval", bad, "--out", str(tmp_path / "v")],
                 ["grid", "--out", str(tmp_path / "g"), "--shards", "s", "--alfred-root", "r", "--spec", bad],
                 ["bench", "preprocess", "--alfred-root", bad],
                 ["bench", "eval", "--alfred-root", bad]):
        _one_line_error(runner.invoke(app, args), 2)


def test_grid_checks_every_cell_first_and_a_dry_run_writes_nothing(tmp_path) -> None:
    out = tmp_path / "g"
    base = ["grid", "--out", str(out), "--shards", "s", "--alfred-root", "r", "--dry-run"]
    runner = CliRunner()
    for extra, why in ((["--perturb", "l,q"], "unknown perturbation 'q'"),
                       (["--perturb", "l,g,s", "--alpha", "x"], "--alpha: 'x' is not a whole number"),
                       (["--perturb", "l,g,s", "--alpha", "0"], "alpha must be >= 1"),
                       (["--perturb", "l,g,s", "--adv-optimizer", "adam"], "optimizer must be one of"),
                       (["--perturb", "none", "--seeds", "0,a"], "--seeds: 'a' is not a whole number")):
        res = runner.invoke(app, base + extra)
        _one_line_error(res, 2)
        assert why in res.stderr and not out.exists()
    res = runner.invoke(app, base + ["--perturb", "none", "--perturb", "l,g,s"])
    assert res.exit_code == 0 and "alfredmat train" in res.stdout and not out.exists()
    res = runner.invoke(app, base + ["--perturb", "l,g,s", "--adv-impl", "fast"])
    _one_line_error(res, 2)
    assert "unknown implementation 'fast'" in res.stderr


def test_grid_crosses_the_implementations_for_the_two_by_two() -> None:
    """--adv-impl fused,naive × --adv-optimizer mat,rdrop: MAT fused and naive, R-Drop (naive only); each cell's
    train command names its implementation where it is not the optimiser's default, and train reads it so."""
    from alfredmat.grid.cells import cell_commands, grid_config
    from alfredmat.grid.config import GridCommand
    from alfredmat.train import resolve_config

    cfg = grid_config(GridCommand("g", "s", "r", perturb=("none", "l,g,s"), adv_optimizer=("mat", "rdrop"),
                                  adv_impl=("fused", "naive")))
    specs = cfg.specs()
    assert [s.name for s in specs] == ["hlsm-s0", "mat-lgs-a7-s0", "mat-lgs-a7-naive-s0", "rdrop-lgs-a7-s0"]
    impls = []
    for spec in specs:
        train = cell_commands(cfg, spec, resume=False)[0]
        flags = dict(zip(train[2::2], train[3::2]))
        impls.append(flags.get("--adv-impl"))
        if "--perturb" in flags and flags["--perturb"] != "none":
            overrides = {"adversarial.optimizer": flags["--adv-optimizer"], "adversarial.impl": flags.get("--adv-impl", "auto")}
            impls[-1] = (impls[-1], resolve_config("out", overrides).adversarial.implementation)
    assert impls == [None, (None, "fused"), ("naive", "naive"), (None, "naive")]


def test_eval_results_on_stdout_bar_on_stderr_and_json(tiny_alfred, tmp_path) -> None:
    root = tiny_alfred[0]
    args = [sys.executable, "-m", "alfredmat", "eval", "--policy", "expert", "--split", "seen", "--alfred-root",
            str(root), "--limit", "3"]
    proc = subprocess.run(args + ["--out", str(tmp_path / "e")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("3 episodes: SR ") and len(proc.stdout.splitlines()) == 1
    assert "━" not in proc.stdout and "━" in proc.stderr
    js = subprocess.run(args + ["--out", str(tmp_path / "j"), "--json", "--no-progress"], capture_output=True, text=True)
    summary = json.loads(js.stdout)
    assert summary["episodes"] == 3 and summary["SR"] == 1.0 and summary["split"] == "valid_seen"
    assert summary["out"] == str(tmp_path / "j") and js.stderr == ""


def test_preprocess_and_report_json(tiny_alfred, tmp_path) -> None:
    res = CliRunner().invoke(app, ["preprocess", "--alfred-root", str(tiny_alfred[0]), "--out", str(tmp_path / "s"),
                                   "--splits", "valid_seen", "--workers", "1", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert [s["split"] for s in summary["splits"]] == ["valid_seen"] and summary["splits"][0]["rejected"] == 0
    from test_report import make_run

    runs = [make_run(tmp_path / "runs", f"r{s}", "none", 0, s, [1, 0, 1]) for s in (0, 1)]
    res = CliRunner().invoke(app, ["report", *map(str, runs), str(tmp_path / "nothing"), "--out",
                                   str(tmp_path / "rep"), "--format", "md", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert [Path(f).name for f in summary["files"]][0] == "report.md" and len(summary["skipped"]) == 1
    assert "left out" in res.stderr
    res = CliRunner().invoke(app, ["report", *map(str, runs), "--out", str(tmp_path / "rep2"), "--baseline", "villa-lgs-a7"])
    assert res.exit_code != 0 and "--baseline villa-lgs-a7: no row of that name among the runs (rows: hlsm)" in res.output
    assert not (tmp_path / "rep2").exists()  # nothing written for a wrong option
