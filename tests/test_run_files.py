"""Each file of an evaluation directory has one reader (evaluate/records.py's RunDir), and viz goes through it."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pytest

from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.records import RunDir
from alfredmat.util.errors import UnreadableFileError
from alfredmat.viz import VizConfig, eval_config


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
