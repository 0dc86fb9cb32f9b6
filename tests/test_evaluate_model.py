"""Closed-loop evaluation of a trained model: determinism, resume, teacher-forced F1, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from alfredmat.evaluate.job import EvalConfig, run
from alfredmat.evaluate.teacher_forced import per_type_scores


@pytest.fixture(scope="module")
def tiny_run(valid_shards: Path, tmp_path_factory) -> Path:
    """A tiny-LM model trained for a few steps on valid_unseen shards (enough to act, not to succeed)."""
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train

    out = tmp_path_factory.mktemp("run") / "tiny"
    cfg = resolve_config(str(out), {"data.shards": str(valid_shards / "valid_unseen"), "lm.name": "tiny",
                                    "adversarial.perturb": "none", "max_steps": 12, "data.batch_size": 4,
                                    "progress": False, "seed": 0})
    train(cfg)
    return out


def _eval(run_dir: Path, alfred_root: Path, out: Path, limit: int, **kw) -> dict:
    cfg = EvalConfig(str(alfred_root), "unseen", str(out), "model", limit=limit, run=str(run_dir), **kw)
    return run(cfg)


def test_same_seed_same_episodes(tiny_run, alfred_root, tmp_path):
    for sample in (False, True):
        a = _eval(tiny_run, alfred_root, tmp_path / f"a{sample}", 6, sample=sample, seed=3)
        b = _eval(tiny_run, alfred_root, tmp_path / f"b{sample}", 6, sample=sample, seed=3)
        ea = (tmp_path / f"a{sample}" / "episodes.jsonl").read_bytes()
        assert ea == (tmp_path / f"b{sample}" / "episodes.jsonl").read_bytes()
        assert len(ea.splitlines()) == 6 and a["per_subgoal_f1"] == b["per_subgoal_f1"]


def test_resume_does_not_repeat_finished_episodes(tiny_run, alfred_root, tmp_path):
    out = tmp_path / "e"
    _eval(tiny_run, alfred_root, out, 3)
    first = (out / "episodes.jsonl").read_text().splitlines()
    res = _eval(tiny_run, alfred_root, out, 6)
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert lines[:3] == first and len(lines) == 6
    ref = tmp_path / "ref"
    _eval(tiny_run, alfred_root, ref, 6)
    assert (ref / "episodes.jsonl").read_text().splitlines() == lines
    assert len(res["successes"]) + len(res["failures"]) == 6


def test_results_carry_f1_and_teacher_forced_figures(tiny_run, alfred_root, tmp_path):
    res = _eval(tiny_run, alfred_root, tmp_path / "e", 4)
    f1 = json.loads((tmp_path / "e" / "f1.json").read_text())
    assert set(res["per_subgoal_f1"]) == set(f1["per_type"]) and "PickupObject" in f1["per_type"]
    assert all(0 <= v <= 1 for v in res["per_subgoal_f1"].values())
    assert f1["episodes"] == 4 and f1["steps"] > 4
    for rec in map(json.loads, (tmp_path / "e" / "episodes.jsonl").read_text().splitlines()):
        assert rec["path_len"] <= 1000 and rec["failures"] <= 10


def test_per_type_scores_by_hand():
    truth = np.array([0, 0, 1, 1, 7])
    pred = np.array([0, 1, 1, 1, 0])
    s = per_type_scores(truth, pred)
    assert s["PickupObject"].precision == 0.5 and s["PickupObject"].recall == 0.5 and s["PickupObject"].support == 2
    assert s["PutObject"].precision == pytest.approx(2 / 3) and s["PutObject"].recall == 1.0
    assert s["Stop"].f1 == 0.0 and "OpenObject" not in s


def test_a_missing_checkpoint_fails_before_anything_is_written(alfred_root, tmp_path):
    """`eval --run /bad` used to create --out (config, identity, an empty episodes.jsonl) and build the
    static-object inventory before it noticed that there was no model to evaluate."""
    out = tmp_path / "out"
    with pytest.raises(Exception, match="no checkpoint"):
        _eval(tmp_path / "no-such-run", alfred_root, out, limit=1)
    assert not out.exists()


def test_teacher_forced_figures_are_reused_only_for_the_same_source(tiny_run, alfred_root, tmp_path, monkeypatch):
    """A language profile's evaluation copies the original's f1.json (the figures read the shards, not the
    reworded text) instead of computing them again; a different limit, or an f1.json without `source`
    (written before it existed), is computed anew. The reused figures equal a direct computation."""
    import shutil

    import alfredmat.evaluate.teacher_forced as tf_module
    from alfredmat.train.checkpoint import load_predictor

    run_dir = tmp_path / "run"
    shutil.copytree(tiny_run, run_dir)
    calls = []
    real = tf_module.teacher_forced
    monkeypatch.setattr(tf_module, "teacher_forced", lambda *a, **k: calls.append(k) or real(*a, **k))
    orig = _eval(run_dir, alfred_root, run_dir / "eval" / "valid_unseen", 4)
    assert len(calls) == 1
    typos = _eval(run_dir, alfred_root, run_dir / "eval-lang-typos" / "valid_unseen", 4, language="typos")
    assert len(calls) == 1  # reused
    assert typos["per_subgoal_f1"] == orig["per_subgoal_f1"] and typos["teacher_forced"] == orig["teacher_forced"]
    f1 = run_dir / "eval-lang-typos" / "valid_unseen" / "f1.json"
    assert f1.read_bytes() == (run_dir / "eval" / "valid_unseen" / "f1.json").read_bytes()
    shards = json.loads(f1.read_text())["shards"]
    direct = real(load_predictor(str(run_dir), "cpu"), shards, limit_episodes=4, show_progress=False)
    assert typos["per_subgoal_f1"] == {t: s.f1 for t, s in direct.per_type.items()}
    assert typos["teacher_forced"]["steps"] == direct.steps
    _eval(run_dir, alfred_root, run_dir / "eval-lang-drop" / "valid_unseen", 5, language="drop")
    assert len(calls) == 2 and calls[-1]["limit_episodes"] == 5  # another limit: other figures
    for d in ("eval", "eval-lang-typos"):  # as written before `source` existed
        data = json.loads((run_dir / d / "valid_unseen" / "f1.json").read_text())
        data.pop("source")
        (run_dir / d / "valid_unseen" / "f1.json").write_text(json.dumps(data))
    _eval(run_dir, alfred_root, run_dir / "eval-lang-typos" / "valid_unseen", 4, language="typos")
    assert len(calls) == 3
