"""`alfredmat bench gpu`: the dry run plans and validates all five steps on a CPU machine, in seconds.

The real run needs a GPU (none was lent to the project); these tests keep its plan from rotting: every
planned command is parsed by the CLI's own parser, so a renamed option fails here.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from alfredmat.bench.gpu_calls import time_steps
from alfredmat.bench.gpu_checks import curves_agree, evaluate_checks, mat_nontrivial
from alfredmat.bench.gpu_plan import Step, plan
from alfredmat.bench.gpu_validate import validate
from alfredmat.cli import app

STEPS = ["1_preprocess", "2_train", "3_eval", "4_bench", "5_torchrun"]
CHECKS = {"1_preprocess": {"no_error", "within_budget"},
          "2_train": {"no_error", "within_budget", "bf16_on_cuda", "loss_curves_agree", "mat_diagnostics_bf16"},
          "3_eval": {"no_error", "within_budget", "evaluates_on_cpu"},
          "4_bench": {"no_error", "within_budget", "timings_recorded"},
          "5_torchrun": {"no_error", "within_budget", "ddp_trains"}}


@pytest.fixture()
def alfred_src(tmp_path: Path) -> Path:
    """A stand-in for ../shared/alfred: the dry run only checks that unpack.py is there."""
    src = tmp_path / "alfred-src"
    src.mkdir()
    (src / "unpack.py").write_text("")
    return src


def _plan(tmp_path: Path, alfred_src: Path, gpus: int = 1) -> list[Step]:
    return plan(tmp_path / "work", alfred_src, gpus)


def test_dry_run_plans_and_validates_every_step(tmp_path: Path, alfred_src: Path) -> None:
    out = tmp_path / "plan.json"
    res = CliRunner().invoke(app, ["bench", "gpu", "--dry-run", "--out", str(out), "--work", str(tmp_path / "work"),
                                   "--alfred-src", str(alfred_src)])
    assert res.exit_code == 0, res.output
    assert "planned and validated" in res.output
    s = json.loads(out.read_text())
    assert s["dry_run"] is True and s["passed"] is None and s["validation_errors"] == []
    assert [st["name"] for st in s["steps"]] == STEPS
    assert s["total_budget_s"] <= 480  # 8 minutes on one H100
    for st in s["steps"]:
        assert {c["name"] for c in st["checks"]} == CHECKS[st["name"]]
        assert all(c["pass"] is None for c in st["checks"])  # nothing ran
        assert st["actions"] and all(("argv" in a) != ("call" in a) and not a["error"] for a in st["actions"])
        assert st["budget_s"] > 0
    assert not (tmp_path / "work").exists()  # a dry run creates nothing
    shells = [a["shell"] for st in s["steps"] for a in st["actions"] if "shell" in a]
    train = [c for c in shells if " train " in c and "torch.distributed.run" not in c]
    assert len(train) == 3 and sum("--device cuda" in c and "--max-steps 300" in c for c in train) == 2
    assert any("--lm minilm --device cpu --max-steps 30" in c for c in train)
    assert any("--nproc_per_node 2" in c and "--device cuda" in c for c in shells)
    assert sum(" eval " in c and "--limit 100" in c for c in shells) == 2
    calls = [a["call"] for st in s["steps"] for a in st["actions"] if "call" in a]
    assert calls == ["make_bert_base_lm", "time_steps"]


def test_one_gpu_skips_torchrun_with_a_message(tmp_path: Path, alfred_src: Path) -> None:
    one, two = _plan(tmp_path, alfred_src, gpus=1)[-1], _plan(tmp_path, alfred_src, gpus=2)[-1]
    assert "needs 2 GPUs" in one.skip and two.skip == ""


@pytest.mark.parametrize("bad, expected", [
    (("--max-steps", "--max-stepz"), "--max-stepz"),  # a renamed option
    (("cuda", "cdua"), "cdua"),  # a value the option's callback refuses
])
def test_validation_fails_a_broken_command(tmp_path: Path, alfred_src: Path, bad: tuple[str, str],
                                           expected: str) -> None:
    steps = _plan(tmp_path, alfred_src)
    action = steps[1].actions[1]  # the BERT-base CUDA train command
    action.argv = [bad[1] if a == bad[0] else a for a in action.argv]
    errors = validate(steps, tmp_path / "work", alfred_src, app)
    assert len(errors) == 1 and expected in errors[0] and errors[0].startswith("2_train")
    assert action.error


def test_validation_fails_bad_torchrun_and_call_arguments(tmp_path: Path, alfred_src: Path) -> None:
    steps = _plan(tmp_path, alfred_src)
    steps[4].actions[0].argv = [a.replace("--nproc_per_node", "--nprocs_per_node") for a in steps[4].actions[0].argv]
    steps[3].actions[0].kwargs["repeat"] = 5
    errors = validate(steps, tmp_path / "work", alfred_src, app)
    assert len(errors) == 2 and "repeat" in errors[0] and "torchrun refuses" in errors[1]


def test_validation_needs_the_data_and_an_empty_work_dir(tmp_path: Path) -> None:
    work = tmp_path / "work"
    (work / "old").mkdir(parents=True)
    errors = validate([], work, tmp_path / "nowhere", app)
    assert any("not empty" in e for e in errors) and any("unpack.py" in e for e in errors)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_real_run_without_cuda_is_a_one_line_error(tmp_path: Path, alfred_src: Path) -> None:
    res = CliRunner().invoke(app, ["bench", "gpu", "--out", str(tmp_path / "s.json"), "--alfred-src", str(alfred_src),
                                   "--work", str(tmp_path / "work")])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: no CUDA device") and "--dry-run" in lines[0]
    assert not (tmp_path / "s.json").exists()


def test_loss_curve_tolerance() -> None:
    cpu = [28.7, 27.0, 27.1, 24.8, 28.7]
    ok, d = curves_agree([x * 1.004 for x in cpu], cpu)  # dropout-sized noise passes
    assert ok and d["max_rel"] == pytest.approx(0.004, abs=1e-5)
    assert not curves_agree(cpu[1:] + cpu[:1], cpu)[0]  # a shifted data order fails
    assert not curves_agree([float("nan")] + cpu[1:], cpu)[0]
    assert not curves_agree(cpu[:3], cpu)[0]


def test_mat_diagnostics_thresholds() -> None:
    good = {"delta_ratio_l": 0.03, "delta_ratio_g": 0.03, "delta_ratio_s": 0.03, "kl": 1.2e-4, "adv_gain": 0.07,
            "loss": 20.0}
    assert mat_nontrivial([good] * 3)[0]
    for key, value in [("delta_ratio_g", 0.0), ("delta_ratio_s", 1.2), ("kl", 1e-6), ("adv_gain", -0.2),
                       ("loss", float("inf"))]:
        ok, detail = mat_nontrivial([good, {**good, key: value}, good])
        assert not ok, (key, detail)
    assert not mat_nontrivial([])[0]


def test_checks_read_the_runs(tmp_path: Path, alfred_src: Path) -> None:
    step = _plan(tmp_path, alfred_src)[1]
    rec = {"delta_ratio_l": 0.03, "delta_ratio_g": 0.03, "delta_ratio_s": 0.03, "kl": 2e-4, "adv_gain": 0.1}
    for name, steps, scale in [("bert-cuda", 300, 1.0), ("minilm-cuda", 300, 1.003), ("minilm-cpu", 30, 1.0)]:
        run = tmp_path / "work" / "runs" / name
        run.mkdir(parents=True)
        (run / "metrics.jsonl").write_text("".join(json.dumps({**rec, "step": i + 1, "loss": (20 + i % 7) * scale})
                                                   + "\n" for i in range(steps)))
        (run / "config.toml").write_text(f'device = "{"cpu" if "cpu" in name else "cuda"}"\nbf16 = true\n')
    for a in step.actions:
        a.rc = 0
    step.seconds = 100.0
    evaluate_checks(step, tmp_path / "work")
    assert {c.name: c.pass_ for c in step.checks} == dict.fromkeys(CHECKS["2_train"], True)
    assert next(c for c in step.checks if c.name == "loss_curves_agree").detail["steps"] == 30


def test_time_steps_on_cpu_with_the_tiny_shape() -> None:
    r = time_steps(device="cpu", lm="tiny", repeats=1, naive_repeats=1, alpha=2)
    assert r["device"] == "cpu" and r["bf16"] is False
    assert all(r[k] > 0 for k in ("clean_ms", "mat_fused_ms", "mat_naive_ms"))
    assert r["fused_over_clean"] > 0 and r["lm_parameters"] > 0
