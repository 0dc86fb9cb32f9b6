"""The command line: the flag tables of train, preprocess and eval agree with their configs, choices agree
with the jobs, --version, --help keeps its bracketed words, one exit code per kind of error, results on
stdout and bars on stderr, --json, and grid's checks before anything runs."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys
import typing
from dataclasses import MISSING, fields, is_dataclass
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from alfredmat import cli
from alfredmat.cli import TRAIN_FLAGS, app, show_default, split_list
from alfredmat.train.config import TrainConfig

# TrainConfig fields with no flag of their own: set with --config (a run's config.toml layout).
CONFIG_ONLY = {"bf16", "optim.weight_decay", "optim.beta1", "optim.beta2", "adversarial.eps_num"}
CONFIG_ONLY_SECTIONS = ("model.", "lm.tiny.")  # the model's shape: set with --config
FLAGGED_IN_CONFIG_ONLY_SECTIONS = {"model.lm_readout"}  # a recipe choice, not a shape
NOT_FLAGS = {"out", "config", "resume"}  # train's own options: the run directory, the settings file, resume


def _leaves(obj: object, prefix: str = "") -> dict[str, object]:
    """Every leaf field of a config dataclass (dotted name → default)."""
    out: dict[str, object] = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        out.update(_leaves(value, f"{prefix}{f.name}.") if is_dataclass(value) else {prefix + f.name: value})
    return out


def _command(name: str):
    group = typer.main.get_command(app)
    return group.commands[name]


def test_every_train_flag_sets_one_config_field_with_its_default() -> None:
    defaults = _leaves(TrainConfig())
    params = {p.name: p for p in _command("train").params}
    assert set(TRAIN_FLAGS) == set(params) - NOT_FLAGS  # every option is in the table, and only options
    targets = [field for field, _ in TRAIN_FLAGS.values()]
    assert len(targets) == len(set(targets))  # exactly one flag per field
    for name, (field, shown) in TRAIN_FLAGS.items():
        assert field in defaults, f"--{name} sets {field}, which TrainConfig does not have"
        p = params[name]
        decls = "/".join([p.opts[0], *p.secondary_opts])
        assert shown == show_default(defaults[field], decls), (name, shown, defaults[field])
        assert p.default is None  # the config's default (or --config's, or the resumed run's) applies
        assert not shown or shown in p.help, (name, p.help)
    unflagged = set(defaults) - set(targets) - {"out"}
    assert unflagged == {f for f in defaults if f in CONFIG_ONLY or f.startswith(CONFIG_ONLY_SECTIONS)
                         } - FLAGGED_IN_CONFIG_ONLY_SECTIONS


def _field_defaults(cls: type) -> dict[str, object]:
    """Each field of a config dataclass and its default (... for a required one)."""
    return {f.name: f.default if f.default is not MISSING else
            f.default_factory() if f.default_factory is not MISSING else ... for f in fields(cls)}


@pytest.mark.parametrize("command,table,own_defaults,config,config_only,own_options", [
    ("preprocess", cli.PREPROCESS_FLAGS, {}, "alfredmat.preprocess.run:PreprocessConfig", {"show_progress"},
     {"as_json"}),
    ("eval", cli.EVAL_FLAGS, cli.EVAL_OWN_DEFAULTS, "alfredmat.evaluate.job:EvalConfig",
     {"limits", "perception_profile", "language_profile"},
     {"progress", "as_json", "subgoals", "workers"}),  # workers: how, not what (the same records)
])
def test_every_preprocess_and_eval_flag_sets_its_config_field(command, table, own_defaults, config, config_only,
                                                              own_options) -> None:
    """As for train: each option is one field of the command's config, with the field's default, except the
    command-line defaults the table lists with their reason (eval --policy model: EvalConfig's is expert)."""
    module, name = config.split(":")
    defaults = _field_defaults(getattr(importlib.import_module(module), name))
    params = {p.name: p for p in _command(command).params}
    assert set(table) == set(params) - own_options  # every option is in the table, and only options
    assert set(table) == set(defaults) - config_only  # one option per field, config_only set by the job itself
    differ = set()
    for opt, default in table.items():
        p = params[opt]
        assert p.required == (default is ...) and (default is ... or p.default == default), (opt, p.default)
        field = defaults[opt]
        if (split_list(default) if isinstance(field, tuple) else default) != field:
            differ.add(opt)
    assert differ == set(own_defaults)


def test_choices_are_the_jobs_own() -> None:
    from alfredmat.adversarial import IMPLS, OPTIMIZERS, STEPS
    from alfredmat.evaluate.config import POLICIES
    from alfredmat.model.config import LM_READOUTS
    from alfredmat.sim.expert import EXPERT_NAV

    def values(alias) -> set[str]:
        return set(typing.get_args(alias))

    assert values(cli.AdvOptimizer) == set(OPTIMIZERS) and values(cli.AdvImpl) == set(IMPLS)
    assert values(cli.AdvStep) == set(STEPS) and values(cli.Policy) == set(POLICIES)
    assert values(cli.ExpertNav) == set(EXPERT_NAV) and values(cli.TrainDevice) == {"auto", "cpu", "cuda"}
    assert values(cli.LMReadout) == set(LM_READOUTS)
    out = CliRunner().invoke(app, ["train", "--help"], env={"COLUMNS": "250"}).output
    assert "mat|villa|reference|rdrop" in out and "literal|scaled" in out and "auto|cpu|cuda" in out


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
