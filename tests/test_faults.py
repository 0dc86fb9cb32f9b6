"""No silent wrong results, no tracebacks (issue 30): interrupted, concurrent and duplicated evaluations
count each episode once; damaged files, unwritable outputs and ordinary mistakes end in one `Error:` line
(exit 2). All on the generated mini-ALFRED (the `tiny_alfred` fixture) with the expert or a 2-step model.
The new modules are imported inside the tests, so that each test fails for its own reason on code
without them."""

from __future__ import annotations

import json
import os
import random
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from alfredmat.cli import app
from alfredmat.evaluate.job import EvalConfig
from alfredmat.evaluate.job import run as evaluate
from alfredmat.sim import WORLD_VERSION

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()


def cli(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def one_error_line(res, code: int = 2) -> str:
    """The result is exit `code` with exactly one line, `Error: ...`, and no traceback; returns the line."""
    out = res.stderr.strip()  # stdout may hold results printed before the error (grid's commands)
    assert res.exit_code == code, (res.exit_code, out, res.exception)
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert len(out.splitlines()) == 1 and out.startswith("Error: "), out
    return out


def records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "episodes.jsonl").read_bytes().splitlines()]


def counted(res: dict) -> int:
    return res["results"]["all"]["success"]["num_evals"] + len(res["errors"])


def expert(root: Path, out: Path, limit: int | None = 6) -> EvalConfig:
    return EvalConfig(str(root), "train", str(out), "expert", limit=limit)


@pytest.fixture(scope="module")
def reference(tiny_alfred, tmp_path_factory) -> tuple[Path, list[dict], dict]:
    """An uninterrupted expert evaluation of 6 train episodes: its directory, records, results."""
    out = tmp_path_factory.mktemp("reference") / "ev"
    res = evaluate(expert(tiny_alfred[0], out))
    return out, records(out), res


@pytest.fixture(scope="module")
def model_run(tiny_alfred, tmp_path_factory) -> Path:
    """A tiny-LM model trained for 2 steps on the generated root's train shards."""
    from alfredmat.train import resolve_config
    from alfredmat.train import run as train

    out = tmp_path_factory.mktemp("model") / "run"
    train(resolve_config(str(out), {"data.shards": str(tiny_alfred[1] / "train"), "lm.name": "tiny",
                                    "adversarial.perturb": "none", "max_steps": 2, "progress": False}))
    return out


def copy_run(run: Path, dst: Path) -> Path:
    shutil.copytree(run, dst, ignore=shutil.ignore_patterns("eval"))
    return dst


# --- wrong numbers with exit 0 -------------------------------------------------------------------------

@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(0.0, 1.0))
def test_a_resume_after_a_torn_write_gives_the_uninterrupted_records(tiny_alfred, reference, tmp_path_factory, frac):
    """episodes.jsonl cut at any byte (a kill mid-write), then rerun: exactly the uninterrupted records."""
    ref_dir, ref, ref_res = reference
    out = tmp_path_factory.mktemp("torn") / "ev"
    shutil.copytree(ref_dir, out)
    data = (ref_dir / "episodes.jsonl").read_bytes()
    (out / "episodes.jsonl").write_bytes(data[: int(frac * len(data))])
    (out / "results.json").unlink()
    res = evaluate(expert(tiny_alfred[0], out))
    got = records(out)
    assert sorted(got, key=lambda r: (r["task"], r["repeat_idx"])) == sorted(ref, key=lambda r: (r["task"], r["repeat_idx"]))
    assert counted(res) == len(ref) and res["results"] == ref_res["results"]


def test_the_append_primitive_cuts_a_torn_tail_and_keeps_a_whole_one(tmp_path):
    from alfredmat.util.jsonl import appender, read_jsonl

    f = tmp_path / "x.jsonl"
    f.write_bytes(b'{"a":1}\n{"a":2')  # torn
    assert read_jsonl(f) == [{"a": 1}]
    with appender(f) as append:
        append({"a": 3})
    assert read_jsonl(f) == [{"a": 1}, {"a": 3}] and f.read_bytes().endswith(b"\n")
    f.write_bytes(b'{"a":1}\n{"a":2}')  # whole, only the newline lost: kept
    assert read_jsonl(f) == [{"a": 1}, {"a": 2}]
    with appender(f) as append:
        append({"a": 3})
    assert read_jsonl(f) == [{"a": 1}, {"a": 2}, {"a": 3}]


def test_duplicate_records_count_once(tiny_alfred, reference, tmp_path):
    """episodes.jsonl holding every episode twice (two unlocked runs of an older alfredmat)."""
    ref_dir, ref, ref_res = reference
    out = tmp_path / "ev"
    shutil.copytree(ref_dir, out)
    data = (out / "episodes.jsonl").read_bytes()
    (out / "episodes.jsonl").write_bytes(data + data)
    res = evaluate(expert(tiny_alfred[0], out))
    assert counted(res) == len(ref) and res["results"] == ref_res["results"]


def test_a_second_evaluation_into_a_held_directory_is_refused(tiny_alfred, tmp_path):
    from alfredmat.util.lock import run_lock

    out = tmp_path / "ev"
    with run_lock(out, "an evaluation"):  # a live evaluation, here in this process
        res = cli("eval", "--policy", "expert", "--split", "train", "--alfred-root", tiny_alfred[0], "--out", out,
                  "--limit", "3", "--no-progress")
    line = one_error_line(res)
    assert f"pid {os.getpid()} on host {socket.gethostname()}" in line and "in use" in line
    assert not (out / "episodes.jsonl").exists()


def test_a_stale_lock_is_taken_over(tiny_alfred, tmp_path, caplog):
    """A lock file left by a killed evaluation (its pid gone, no flock held) does not block the rerun."""
    out = tmp_path / "ev"
    out.mkdir()
    (out / ".lock").write_text(json.dumps({"pid": 999999, "host": socket.gethostname(), "since": "then"}))
    res = evaluate(expert(tiny_alfred[0], out, limit=3))
    assert counted(res) == 3 and "stale lock of pid 999999" in caplog.text and not (out / ".lock").exists()


def test_two_evaluations_started_together_count_each_episode_once(tiny_alfred, reference, tmp_path):
    ref_dir, ref, _ = reference
    out = tmp_path / "ev"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "alfredmat", "eval", "--policy", "expert", "--split", "train", "--alfred-root",
           str(tiny_alfred[0]), "--out", str(out), "--limit", "6", "--no-progress"]
    procs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
             for _ in range(2)]
    outs = [(p.wait(timeout=600), p.stderr.read()) for p in procs]
    assert all("Traceback" not in e for _, e in outs), outs
    for code, err in outs:  # each either did the work, found it done, or was refused in one line
        assert code == 0 or (code == 2 and err.strip().splitlines()[-1].startswith("Error: ") and "in use" in err)
    assert len(records(out)) == len(ref)
    assert counted(json.loads((out / "results.json").read_text())) == len(ref)


def test_a_run_evaluated_on_another_root_is_an_error_unless_stated(model_run, tiny_alfred, tmp_path):
    """The run's shards and inventory belong to the root it was trained on; another generated root has the
    same scene numbers and other trials and furniture."""
    from alfredmat.preprocess.run import PreprocessConfig
    from alfredmat.preprocess.run import run as preprocess
    from alfredmat.synth.writer import SynthConfig
    from alfredmat.synth.writer import run as synth

    other = tmp_path / "other"
    synth(SynthConfig(other, scenes=4, episodes_per_scene=3, seed=2))
    out = tmp_path / "ev"
    args = ("eval", "--run", model_run, "--split", "unseen", "--alfred-root", other, "--out", out, "--limit", "2",
            "--no-progress")
    line = one_error_line(cli(*args))
    assert "another root" in line and "--shards" in line and not out.exists()
    preprocess(PreprocessConfig(str(other), str(tmp_path / "shards"), ("valid_unseen",), workers=1,
                                show_progress=False))
    res = cli(*args, "--shards", tmp_path / "shards" / "valid_unseen")
    assert res.exit_code == 0, res.output
    inputs = json.loads((out / "results.json").read_text())["inputs"]
    assert inputs["shards"] == {**inputs["shards"], "path": str(tmp_path / "shards" / "valid_unseen"), "stated": True,
                                "trials_not_in_root": 0}
    assert inputs["inventory"]["path"] == str(tmp_path / "shards" / "inventory.json")


def _as_older_world(shards: Path) -> None:
    """Make a shard split look replayed before world versions were numbered (its manifest without the key)."""
    m = json.loads((shards / "manifest.json").read_text())
    m.pop("world_version")
    (shards / "manifest.json").write_text(json.dumps(m))


def test_shards_of_another_world_are_an_error_unless_stated(model_run, tiny_alfred, tmp_path):
    """The F1 of shards replayed under other world rules is scored on maps no episode sees: found next to the
    run they are refused (one line naming the manifest), stated they are used with a warning; a run trained on
    another world's maps is evaluated and says so in results.json's inputs.world."""
    shards = tmp_path / "shards"
    shutil.copytree(tiny_alfred[1], shards)
    _as_older_world(shards / "valid_unseen")
    _as_older_world(shards / "train")
    run = copy_run(model_run, tmp_path / "run")
    cfg = run / "config.toml"
    cfg.write_text(cfg.read_text().replace(str(tiny_alfred[1] / "train"), str(shards / "train")))
    out = tmp_path / "ev"
    args = ("eval", "--run", run, "--split", "unseen", "--alfred-root", tiny_alfred[0], "--out", out, "--limit", "2",
            "--no-progress")
    line = one_error_line(cli(*args))
    assert str(shards / "valid_unseen" / "manifest.json") in line and "world version 1" in line
    assert "preprocess" in line and not out.exists()
    res = cli(*args, "--shards", shards / "valid_unseen")
    assert res.exit_code == 0, res.output
    world = json.loads((out / "results.json").read_text())["inputs"]["world"]
    assert world == {"version": WORLD_VERSION, "eval_shards": 1, "training_shards": 1} and WORLD_VERSION >= 2


def test_the_same_root_records_its_inputs(model_run, tiny_alfred, tmp_path):
    res = evaluate(EvalConfig(str(tiny_alfred[0]), "unseen", str(tmp_path / "ev"), "model", run=str(model_run), limit=2))
    assert res["inputs"]["shards"]["path"] == str(tiny_alfred[1] / "valid_unseen")
    assert res["inputs"]["shards"]["stated"] is False and res["inputs"]["shards"]["trials_not_in_root"] == 0
    assert res["inputs"]["inventory"]["digest"] == json.loads((tiny_alfred[1] / "inventory.json").read_text())["digest"]
    assert res["inputs"]["world"]["eval_shards"] == res["inputs"]["world"]["training_shards"] == WORLD_VERSION


@pytest.mark.parametrize("command", ["train", "grid"])
def test_an_empty_perturbation_set_is_an_error(command, tiny_alfred, tmp_path):
    root, shards = tiny_alfred
    args = {"train": ("train", "--shards", shards / "train", "--out", tmp_path / "r", "--perturb", ""),
            "grid": ("grid", "--out", tmp_path / "g", "--shards", shards, "--alfred-root", root, "--perturb", "",
                     "--dry-run")}[command]
    line = one_error_line(cli(*args))
    assert "none" in line and not (tmp_path / "r").exists()


# --- damaged files -------------------------------------------------------------------------------------

DAMAGE = {"truncated": lambda b: b[: len(b) // 2], "random-bytes": lambda b: bytes(range(256)) * (len(b) // 256),
          "empty": lambda b: b""}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
@pytest.mark.parametrize("command", ["eval", "viz", "train-resume"])
def test_a_damaged_checkpoint_is_one_line(model_run, tiny_alfred, tmp_path, damage, command):
    run = copy_run(model_run, tmp_path / "run")
    ck = next(run.glob("checkpoints/step_*/checkpoint.pt"))
    ck.write_bytes(DAMAGE[damage](ck.read_bytes()))
    args = {"eval": ("eval", "--run", run, "--split", "unseen", "--alfred-root", tiny_alfred[0], "--no-progress"),
            "viz": ("viz", "--run", run, "--split", "unseen", "--index", "0", "--alfred-root", tiny_alfred[0],
                    "--out", tmp_path / "viz"),
            "train-resume": ("train", "--out", run, "--resume", "--no-progress")}[command]
    assert "checkpoint.pt" in one_error_line(cli(*args))
    assert not (run / "eval").exists()


def test_a_corrupt_parquet_page_is_one_line(tiny_alfred, tmp_path):
    bad = tmp_path / "shards"
    shutil.copytree(tiny_alfred[1] / "train", bad)
    f = next(bad.glob("subgoals-*.parquet"))
    b = bytearray(f.read_bytes())
    b[len(b) // 2: len(b) // 2 + 64] = random.Random(0).randbytes(64)
    f.write_bytes(bytes(b))
    line = one_error_line(cli("train", "--shards", bad, "--out", tmp_path / "r", "--lm", "tiny", "--max-steps", "1",
                              "--no-progress"))
    assert str(f) in line and "Parquet" in line


@pytest.mark.parametrize("command", ["eval", "viz", "report"])
def test_a_garbage_run_config_names_the_file(model_run, tiny_alfred, tmp_path, command):
    run = copy_run(model_run, tmp_path / "run")
    (run / "config.toml").write_bytes(b"\x00garbage = = [\n" * 10)
    out = tmp_path / "ev"
    args = {"eval": ("eval", "--run", run, "--split", "unseen", "--alfred-root", tiny_alfred[0], "--out", out,
                     "--no-progress"),
            "viz": ("viz", "--run", run, "--split", "unseen", "--index", "0", "--alfred-root", tiny_alfred[0],
                    "--out", out),
            "report": ("report", run, "--out", out)}[command]
    line = one_error_line(cli(*args))
    assert str(run / "config.toml") in line and not out.exists()


# --- outputs that cannot be written, ordinary mistakes -----------------------------------------------

def _out_cases(root: Path, shards: Path, reference: Path, tmp: Path) -> dict[str, tuple]:
    """Each command with `{out}` where the output goes."""
    ready = tmp / "ready"
    ready.mkdir()
    (ready / "config.toml").write_text('seed = 0\n[adversarial]\nperturb = ["l", "g", "s"]\n')
    shutil.copytree(reference, ready / "eval" / "valid_unseen")
    return {
        "synth": ("synth", "--out", "{out}", "--scenes", "2", "--episodes-per-scene", "1"),
        "preprocess": ("preprocess", "--alfred-root", root, "--out", "{out}", "--workers", "1", "--splits",
                       "valid_unseen"),
        "train": ("train", "--shards", shards / "train", "--out", "{out}", "--lm", "tiny", "--max-steps", "1",
                  "--no-progress"),
        "eval": ("eval", "--policy", "expert", "--split", "train", "--alfred-root", root, "--out", "{out}",
                 "--limit", "1", "--no-progress"),
        "report": ("report", ready, "--out", "{out}"),
        "report-archive": ("report", ready, "--out", tmp / "rep", "--archive", "{out}"),
        "grid": ("grid", "--out", "{out}", "--shards", shards, "--alfred-root", root, "--perturb", "none",
                 "--train-args", "--lm tiny --max-steps 1"),
    }


@pytest.mark.parametrize("command", ["preprocess", "train", "eval", "report", "grid"])
def test_an_out_that_is_a_regular_file_is_one_line(command, tiny_alfred, reference, tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x\n")
    args = _out_cases(*tiny_alfred, reference[0], tmp_path)[command]
    line = one_error_line(cli(*(str(f) if a == "{out}" else a for a in args)))
    assert str(f) in line and "is a file" in line and f.read_text() == "x\n"


HAS_UNSHARE = shutil.which("unshare") is not None and subprocess.run(
    ["unshare", "-rm", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not HAS_UNSHARE, reason="needs `unshare -rm` (user and mount namespaces) for a read-only mount")
@pytest.mark.parametrize("command", ["synth", "preprocess", "train", "eval", "report", "report-archive", "grid"])
def test_an_out_on_a_read_only_file_system_is_one_line(command, tiny_alfred, reference, tmp_path):
    """A real read-only mount (tmpfs, ro) in a private mount namespace; the command runs in a subprocess."""
    ro = tmp_path / "ro"
    ro.mkdir()
    args = [str(ro / "out") if a == "{out}" else str(a) for a in _out_cases(*tiny_alfred, reference[0], tmp_path)[command]]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    p = subprocess.run(["unshare", "-rm", "sh", "-c", f'mount -t tmpfs -o ro tmpfs "{ro}" && exec "$@"', "sh",
                        sys.executable, "-m", "alfredmat", *args], capture_output=True, text=True, env=env, timeout=600)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert lines[-1].startswith("Error: ") and "Read-only file system" in lines[-1], p.stderr


def test_report_given_an_evaluation_directory_says_so(reference, tmp_path):
    line = one_error_line(cli("report", reference[0], "--out", tmp_path / "rep"))
    assert "this is an evaluation directory, not a run" in line


def test_a_slurm_dry_run_without_sbatch_says_so(tiny_alfred, tmp_path, monkeypatch, caplog):
    pytest.importorskip("submitit")
    monkeypatch.setenv("PATH", str(tmp_path))  # no sbatch anywhere
    root, shards = tiny_alfred
    args = ("grid", "--out", tmp_path / "g", "--shards", shards, "--alfred-root", root, "--perturb", "none",
            "--launcher", "submitit", "--cluster", "slurm")
    res = cli(*args, "--dry-run")
    assert res.exit_code == 0 and "no `sbatch`" in caplog.text, res.output
    line = one_error_line(cli(*args), code=1)  # a real submission is refused before anything is written
    assert "no `sbatch`" in line and not (tmp_path / "g").exists()


@pytest.mark.parametrize("args", [("train", "--shards", "s", "--out", "r", "--alpha", "0"),
                                  ("eval", "--policy", "expert", "--alfred-root", "a", "--out", "o", "--every", "0"),
                                  ("viz", "--out", "v", "--fps", "0"),
                                  ("eval", "--no-such-option")])
def test_usage_errors_are_one_error_line_with_exit_2(args):
    line = one_error_line(cli(*args))
    assert "--help" in line and "╭" not in line


def test_train_resumes_after_a_torn_metrics_line(model_run, tmp_path):
    """A kill mid-write of metrics.jsonl: the resume drops the torn line instead of refusing to start."""
    run = copy_run(model_run, tmp_path / "run")
    cfg = run / "config.toml"
    cfg.write_text(cfg.read_text().replace(str(model_run), str(run)))
    with (run / "metrics.jsonl").open("ab") as f:
        f.write(b'{"step": 3, "loss": 0.')
    res = cli("train", "--out", run, "--resume", "--max-steps", "3", "--no-progress")
    assert res.exit_code == 0, res.output
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]
