"""Each run file has one reader, in the module that writes it, and every caller goes through it: an evaluation
directory's files (evaluate/records.py's RunDir: identity.json, config.toml, results.json, f1.json,
subgoal_results.json), a grid cell's cell.json (grid/cells.py), a shard directory's manifest.json
(preprocess/manifest.py), a curve's fit.json (evaluate/curve.py) and an archived run's diagnostics.json
(report/archive.py). A damaged file is one line naming it (UnreadableFileError)."""

from __future__ import annotations

import ast
import json
from dataclasses import asdict
from pathlib import Path

import pytest

from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.records import RunDir
from alfredmat.util.errors import UnreadableFileError
from alfredmat.viz import VizConfig, eval_config

PACKAGE = Path(__file__).resolve().parents[1] / "alfredmat"


def _record(d: Path, ec: EvalConfig) -> None:
    RunDir(d).record(ec.identity(), asdict(ec))


def test_the_reader_returns_what_the_record_wrote(tmp_path: Path) -> None:
    ec = EvalConfig("/root", "unseen", str(tmp_path / "ev"), seed=3, every=2)
    assert RunDir(tmp_path / "ev").identity() is None  # nothing recorded yet
    _record(tmp_path / "ev", ec)
    assert RunDir(tmp_path / "ev").identity()["seed"] == 3 and "every" not in RunDir(tmp_path / "ev").identity()
    cfg = RunDir(tmp_path / "ev").config()
    assert (cfg["split"], cfg["seed"], cfg["every"], cfg["limits"]["max_steps"]) == ("valid_unseen", 3, 2, 1000)


def test_viz_reads_an_evaluation_through_its_reader(tmp_path: Path) -> None:
    ev = tmp_path / "ev"
    _record(ev, EvalConfig("/root", "unseen", str(ev), seed=3, expert_nav="computed"))
    got, episodes = eval_config(VizConfig(out=str(tmp_path / "v"), eval_dir=str(ev)))
    assert (got.seed, got.expert_nav, got.split, episodes) == (3, "computed", "valid_unseen", ev / "episodes.jsonl")
    (ev / "config.toml").write_text("seed = [")  # damaged: the reader's one-line error, naming the file
    with pytest.raises(UnreadableFileError, match="config.toml"):
        eval_config(VizConfig(out=str(tmp_path / "v"), eval_dir=str(ev)))


def test_viz_finds_the_runs_own_evaluation_through_its_reader(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    default = run / "eval" / "valid_unseen"
    _record(default, EvalConfig("/root", "unseen", str(default), "model", run=str(run)))
    viz = VizConfig(out=str(tmp_path / "v"), alfred_root="/root", run=str(run))
    assert eval_config(viz)[1] == default / "episodes.jsonl"
    assert eval_config(VizConfig(**{**asdict(viz), "seed": 1}))[1] is None  # another setting: nothing to check
    (default / "identity.json").write_text("{")
    with pytest.raises(UnreadableFileError, match="identity.json"):
        eval_config(viz)


def test_a_resume_may_spell_a_path_another_way_but_not_name_another_one(tmp_path: Path, monkeypatch) -> None:
    """Relative and absolute spellings (and a link) of the same ALFRED root are one run; another root is not."""
    from alfredmat.evaluate.records import RunDirError

    (tmp_path / "root").mkdir()
    (tmp_path / "other").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "root")
    monkeypatch.chdir(tmp_path)
    _record(tmp_path / "ev", EvalConfig("root", "unseen", str(tmp_path / "ev")))
    for same in (str(tmp_path / "root"), "link", "./root"):
        _record(tmp_path / "ev", EvalConfig(same, "unseen", str(tmp_path / "ev")))
    assert RunDir(tmp_path / "ev").identity()["alfred_root"] == "root"  # the record keeps its first spelling
    with pytest.raises(RunDirError, match="alfred_root"):
        _record(tmp_path / "ev", EvalConfig("other", "unseen", str(tmp_path / "ev")))
    with pytest.raises(RunDirError, match="alfred_root"):
        _record(tmp_path / "ev", EvalConfig("missing", "unseen", str(tmp_path / "ev")))


def _one_line_naming(err: pytest.ExceptionInfo, name: str) -> None:
    assert isinstance(err.value, UnreadableFileError) and name in str(err.value).split(":")[0]
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("damage", ['{"successes": [', "[1, 2]", "\xff\xfe"])
def test_a_damaged_results_file_is_one_line_naming_it(tmp_path: Path, damage: str) -> None:
    (tmp_path / "results.json").write_bytes(damage.encode("latin-1"))
    with pytest.raises(UnreadableFileError) as err:
        RunDir(tmp_path).results()
    _one_line_naming(err, "results.json")
    (tmp_path / "subgoals").mkdir()
    (tmp_path / "subgoals" / "subgoal_results.json").write_text(damage)
    with pytest.raises(UnreadableFileError) as err:
        RunDir(tmp_path / "subgoals").results("subgoal_results.json")
    _one_line_naming(err, "subgoal_results.json")
    (tmp_path / "f1.json").write_text(damage)
    with pytest.raises(UnreadableFileError) as err:
        RunDir(tmp_path).f1()
    _one_line_naming(err, "f1.json")
    assert RunDir(tmp_path / "nothing").f1() is None


def test_the_report_reads_results_through_their_reader(tmp_path: Path) -> None:
    """A damaged results.json, f1.json or diagnostics.json leaves its run out of the report with the reader's line."""
    from test_report import make_run

    from alfredmat.report import ReportError, read_run

    run = make_run(tmp_path, "mat", "l,g,s", 7, 0, [1, 0, 1])
    assert read_run(run).splits["valid_unseen"].f1_support == {"PickupObject": 10}
    for name in ("eval/valid_unseen/f1.json", "eval/valid_unseen/results.json"):
        good = (run / name).read_text()
        (run / name).write_text(good[: len(good) // 2])
        with pytest.raises(ReportError, match=name.rsplit("/", 1)[-1] + ": not a valid JSON file"):
            read_run(run)
        (run / name).write_text(good)
    (run / "diagnostics.json").write_text("{")
    with pytest.raises(ReportError, match="diagnostics.json: not a valid JSON file"):
        read_run(run)


def test_a_damaged_cell_record_is_one_line_naming_it(tmp_path: Path) -> None:
    from alfredmat.condition import Condition
    from alfredmat.grid.cells import read_cell_record, write_cell_record
    from alfredmat.grid.config import CellSpec

    assert read_cell_record(tmp_path) == {}
    write_cell_record(tmp_path, "done", "", 12.34, CellSpec(Condition("l,g,s", 7, "mat"), 1))
    rec = read_cell_record(tmp_path)
    assert (rec["status"], rec["seconds"], rec["cell"]["seed"]) == ("done", 12.3, 1)
    (tmp_path / "cell.json").write_text('{"status": "do')
    with pytest.raises(UnreadableFileError) as err:
        read_cell_record(tmp_path)
    _one_line_naming(err, "cell.json")


def test_a_damaged_grid_record_is_one_line_naming_it(tmp_path: Path) -> None:
    from alfredmat.grid.cells import read_grid_record, read_grid_status

    assert read_grid_record(tmp_path) == {} and read_grid_status(tmp_path) == {}
    for name, reader in (("grid.json", read_grid_record), ("status.json", read_grid_status)):
        (tmp_path / name).write_text('{"cells": [')
        with pytest.raises(UnreadableFileError) as err:
            reader(tmp_path)
        _one_line_naming(err, name)


def test_a_damaged_manifest_is_one_line_naming_it(tmp_path: Path) -> None:
    """The shard manifest's one reader (Manifest.read) serves the evaluation's inputs and the curve too."""
    from alfredmat.evaluate.curve import steps_per_epoch
    from alfredmat.evaluate.inputs import training_shards
    from alfredmat.evaluate.job import training_perception
    from alfredmat.model.synthetic import write_synthetic_split
    from alfredmat.preprocess.manifest import Manifest, ManifestError

    shards = write_synthetic_split(tmp_path / "train", n_trajectories=2)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(f'[data]\nshards = "{shards}"\nbatch_size = 1\n')
    cfg = EvalConfig("/root", "unseen", str(tmp_path / "ev"), "model", run=str(run))
    assert training_shards(cfg) == shards and training_perception(cfg) == {"profile": "oracle"}
    assert steps_per_epoch(run, shards) == Manifest.read(shards).counts["annotations"]
    (shards / "manifest.json").write_text('{"split": "train", ')
    for read in (lambda: Manifest.read(shards), lambda: training_perception(cfg), lambda: steps_per_epoch(run, shards)):
        with pytest.raises(ManifestError) as err:
            read()
        _one_line_naming(err, "manifest.json")
    (shards / "manifest.json").write_text(json.dumps({"format_version": "2.0"}))  # JSON, but not a manifest
    with pytest.raises(ManifestError, match="manifest.json: not a shard manifest"):
        Manifest.read(shards)


def test_a_damaged_fit_record_is_one_line_naming_it(tmp_path: Path) -> None:
    from alfredmat.evaluate.curve import read_fit

    assert read_fit(tmp_path) is None
    (tmp_path / "fit.json").write_text('{"requested": 20')
    with pytest.raises(UnreadableFileError) as err:
        read_fit(tmp_path)
    _one_line_naming(err, "fit.json")


# --- no module reads a run file raw -----------------------------------------------------------------------------
RUN_FILES = ("results.json", "cell.json", "manifest.json", "fit.json", "f1.json", "diagnostics.json", "grid.json",
             "status.json")
# the owners' names for them (a raw read through the name is one too)
RUN_FILE_NAMES = {"RESULTS_FILE", "SUBGOAL_RESULTS", "F1_FILE", "CELL_FILE", "MANIFEST_FILE", "FIT_FILE",
                  "DIAGNOSTICS_FILE", "GRID_FILE", "STATUS_FILE"}


def _raw_json_read(node: ast.AST) -> bool:
    """`json.load(...)`, or `json.loads(...)` of a file's text or bytes."""
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and getattr(node.func.value, "id", "") == "json" and node.func.attr in ("load", "loads")):
        return False
    return node.func.attr == "load" or any(t in ast.unparse(node.args[0]) for t in ("read_text(", "read_bytes(", "open("))


def _names_a_run_file(node: ast.AST) -> bool:
    for n in ast.walk(node):
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value.endswith(RUN_FILES):
            return True
        if (isinstance(n, ast.Name) and n.id in RUN_FILE_NAMES) or (isinstance(n, ast.Attribute) and n.attr in RUN_FILE_NAMES):
            return True
    return False


def raw_run_file_reads(tree: ast.AST) -> list[str]:
    """The functions (and the module's top level) that parse JSON from a file raw and name a run file: each
    such file goes through its reader (built on util/errors.py's read_json), so none remains."""
    found = []
    scopes = [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
    for scope in scopes:
        inner = {id(m) for s in ast.walk(scope) if s is not scope and isinstance(s, ast.FunctionDef | ast.AsyncFunctionDef)
                 for m in ast.walk(s)}
        body = [n for n in ast.walk(scope) if id(n) not in inner]
        if any(map(_raw_json_read, body)) and any(_names_a_run_file(n) for n in body if isinstance(n, ast.expr)):
            found.append(scope.name)
    top = [n for n in tree.body if not isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)]
    if any(_raw_json_read(n) for s in top for n in ast.walk(s)) and any(map(_names_a_run_file, top)):
        found.append("<module>")
    return found


def test_no_module_reads_a_run_file_raw() -> None:
    found = {str(f.relative_to(PACKAGE.parent)): bad for f in sorted(PACKAGE.rglob("*.py"))
             if (bad := raw_run_file_reads(ast.parse(f.read_text())))}
    assert found == {}


def test_the_raw_read_check_sees_what_the_callers_did() -> None:
    """The forms the callers used before their readers: a path built beside the read, a name, a nested helper."""
    tree = ast.parse(
        "def a(d):\n    f = d / 'results.json'\n    return json.loads(f.read_text())\n"
        "def b(d):\n    return json.loads((d / CELL_FILE).read_text())\n"
        "def c(d):\n    with open(d / 'manifest.json') as fh:\n        return json.load(fh)\n"
        "def ok(d):\n    return read_json(d / 'results.json')\n"
        "def lines(p):\n    return [json.loads(x) for x in p.read_text().splitlines()]\n")
    assert raw_run_file_reads(tree) == ["a", "b", "c"]


# Every module that parses a JSON file raw, and what it reads: none of them a run file above. A new raw read of a
# run file, even one that gets the file's path from elsewhere, shows up here as a module not in the list.
RAW_JSON_READERS = {
    "alfredmat/util/errors.py": "read_json itself, under every run file's reader",
    "alfredmat/util/lock.py": "an output directory's lock file",
    "alfredmat/sim/reach.py": "the reach allowances shipped with the package",
    "alfredmat/alfred/containment.py": "the containment priors shipped with the package",
    "alfredmat/alfred/landing.py": "the landing heights shipped with the package",
    "alfredmat/alfred/synonyms.py": "ALFRED's traj_data.json and the class list",
    "alfredmat/alfred/inventory.py": "the static-object inventory (its own reader, `Inventory.load`)",
    "alfredmat/evaluate/inputs.py": "ALFRED's layouts (gen/layouts/FloorPlanN-openable.json)",
}


def test_the_raw_json_readers_read_no_run_file() -> None:
    found = {str(f.relative_to(PACKAGE.parent)) for f in sorted(PACKAGE.rglob("*.py"))
             if any(map(_raw_json_read, ast.walk(ast.parse(f.read_text()))))}
    assert found == set(RAW_JSON_READERS)


def test_a_resume_on_another_cpu_is_said(tmp_path: Path, monkeypatch) -> None:
    """starts.jsonl keeps each start's CPU; a resume on a different one returns a warning naming both."""
    from alfredmat.train import rundir
    from alfredmat.util.jsonl import read_jsonl

    cpus = iter(["EPYC; 2 cores; avx2", "EPYC; 2 cores; avx2", "EPYC; 2 cores; avx2 avx512f"])
    monkeypatch.setattr(rundir, "record", lambda out=None: {"git_commit": "abc", "cpu": next(cpus)})
    assert rundir.record_start(tmp_path, 0) is None  # a fresh run
    assert rundir.record_start(tmp_path, 40) is None  # resumed on the same CPU
    warning = rundir.record_start(tmp_path, 80)
    assert warning is not None and "step 80" in warning and "avx512f" in warning and "another CPU" in warning
    assert [r["cpu"] for r in read_jsonl(tmp_path / "starts.jsonl")][-1].endswith("avx512f")
