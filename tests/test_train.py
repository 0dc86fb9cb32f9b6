"""Training job: configuration, learning rates, data order, checkpoints, exact resume, CLI errors."""

from __future__ import annotations

import json
import os
import signal
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from alfredmat.cli import app
from alfredmat.train import (
    Dist,
    OptimConfig,
    TrainConfig,
    config_from_dict,
    epoch_batches,
    learning_rates,
    load_checkpoint,
    load_predictor,
    read_checkpoint,
    resolve_config,
    run,
)
from alfredmat.util.jsonl import read_jsonl

SMALL = {"lm.name": "tiny", "lm.tiny.vocab_size": 300, "lm.tiny.hidden": 32, "lm.tiny.layers": 1,
         "lm.tiny.intermediate": 64, "model.unet_channels": 8, "model.unet_up_channels": 8, "progress": False,
         "optim.lm_warmup_steps": 5, "optim.lm_decay_steps": 500, "device": "cpu"}


def _cfg(out: Path, shards: Path, **overrides) -> TrainConfig:
    return resolve_config(str(out), {**SMALL, "data.shards": str(shards), **overrides})


def _metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_config_round_trips_through_toml(tmp_path, synthetic_shards) -> None:
    import tomli_w

    cfg = _cfg(tmp_path / "r", synthetic_shards, **{"adversarial.perturb": ("l", "s"), "adversarial.alpha": 3})
    again = config_from_dict(tomllib.loads(tomli_w.dumps(cfg.to_dict())))
    assert again == cfg and again.adversarial.perturb == ("l", "s")
    assert _cfg(tmp_path / "r", synthetic_shards, **{"adversarial.perturb": "none"}).adversarial.perturb == ()
    with pytest.raises(ValueError, match="adversarial.bogus"):
        config_from_dict({"adversarial": {"bogus": 1}})


def test_precedence_defaults_file_options(tmp_path) -> None:
    file = tmp_path / "c.toml"
    file.write_text('epochs = 2\n[adversarial]\nalpha = 3\neta = 0.01\n')
    cfg = resolve_config(str(tmp_path / "r"), {"adversarial.alpha": 5}, str(file))
    assert (cfg.epochs, cfg.adversarial.alpha, cfg.adversarial.eta, cfg.adversarial.rho2) == (2, 5, 0.01, 0.999)


def test_lm_learning_rate_warms_up_then_decays() -> None:
    cfg = OptimConfig(lm_lr=1.0, lr=0.5, lm_warmup_steps=4, lm_decay_steps=10)
    lm = [learning_rates(s, cfg)["lm"] for s in (0, 3, 4, 9, 14, 20)]
    assert lm == pytest.approx([0.25, 1.0, 1.0, 0.5, 0.0, 0.0])
    assert learning_rates(7, cfg)["rest"] == 0.5


def test_rank_shares_partition_each_global_batch() -> None:
    single = epoch_batches(10, 4, seed=1, epoch=0, d=Dist())
    r0, r1 = (epoch_batches(10, 4, seed=1, epoch=0, d=Dist(rank=r, world=2)) for r in (0, 1))
    assert len(r0) == len(r1) == 2 and all(len(b) == 2 for b in r0 + r1)
    assert [sorted(a + b) for a, b in zip(r0, r1)] == single[:2]
    assert epoch_batches(10, 4, seed=1, epoch=1, d=Dist()) != single


def test_tiny_training_lowers_the_loss(tmp_path, synthetic_shards) -> None:
    cfg = _cfg(tmp_path / "r", synthetic_shards, **{"epochs": 30, "data.batch_size": 3, "adversarial.alpha": 2,
                                                     "optim.lr": 1e-3, "optim.lm_lr": 1e-3})
    run(cfg)
    clean = [m["clean"] for m in _metrics(tmp_path / "r")]
    assert len(clean) == 180
    assert np.mean(clean[-12:]) < 0.5 * np.mean(clean[:12])  # measured: ~0.12


def test_resume_continues_exactly(tmp_path, synthetic_shards) -> None:
    """Stopped at step 4 of 8 and resumed == uninterrupted, dropout included (RNG is checkpointed)."""
    kw = {"epochs": 2, "data.batch_size": 3, "adversarial.alpha": 2, "model.dropout": 0.1, "lm.tiny.dropout": 0.1,
          "checkpoint_every": 2}
    run(_cfg(tmp_path / "full", synthetic_shards, **kw))
    run(_cfg(tmp_path / "cut", synthetic_shards, max_steps=4, **kw))
    run(resolve_config(str(tmp_path / "cut"), {"max_steps": 0}, resume=True), resume=True)
    full, cut = _metrics(tmp_path / "full"), _metrics(tmp_path / "cut")
    drop = lambda ms: [{k: v for k, v in m.items() if k not in ("seconds", "steps_per_s")} for m in ms]
    assert len(full) == 12 and drop(full) == drop(cut)
    a, b = read_checkpoint(tmp_path / "full")["model"], read_checkpoint(tmp_path / "cut")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").glob("step_*")) == [
        f"step_{s:08d}" for s in (2, 4, 6, 8, 10, 12)]
    starts = lambda run_dir: [r["step"] for r in read_jsonl(run_dir / "starts.jsonl")]
    assert starts(tmp_path / "full") == [0] and starts(tmp_path / "cut") == [0, 4]  # where each run began


def test_resume_refills_a_frozen_lms_cache_as_the_uninterrupted_run_held_it(tmp_path, synthetic_shards,
                                                                           monkeypatch) -> None:
    """A frozen LM keeps each instruction's vector as first computed, whose last bits depend on its batch; a run
    resumed in its second epoch must hold the same vectors as the uninterrupted run, or the two diverge."""
    import alfredmat.train.loop as loop

    seen: dict[str, dict[int, dict[str, torch.Tensor]]] = {}
    real_step = loop.train_step

    def watching(state, batch, cfg, d):
        cache = state.model.language._cache
        seen.setdefault(cfg.out, {})[state.step] = {t: v.clone() for t, v in cache.items()}
        return real_step(state, batch, cfg, d)

    monkeypatch.setattr(loop, "train_step", watching)
    kw = {"epochs": 2, "data.batch_size": 3, "lm.frozen": True, "model.dropout": 0.1, "checkpoint_every": 2}
    run(_cfg(tmp_path / "full", synthetic_shards, **kw))  # 18 annotations / 3: 6 steps an epoch
    run(_cfg(tmp_path / "cut", synthetic_shards, max_steps=8, **kw))
    run(resolve_config(str(tmp_path / "cut"), {"max_steps": 0}, resume=True), resume=True)
    full, resumed = seen[str(tmp_path / "full")][8], seen[str(tmp_path / "cut")][8]  # before step 9, epoch 2
    assert len(full) == 12 and full.keys() == resumed.keys()  # the split's 12 distinct instructions
    assert all(torch.equal(full[t], resumed[t]) for t in full)
    a, b = read_checkpoint(tmp_path / "full")["model"], read_checkpoint(tmp_path / "cut")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def _signal_during_step(monkeypatch, step: int, signum: int = signal.SIGTERM) -> None:
    """Send this process `signum` while it trains step `step` (1-based), as a shutdown or Ctrl-C would."""
    import alfredmat.train.loop as loop

    real_step = loop.train_step

    def signalling(state, batch, cfg, d):
        if state.step + 1 == step:
            os.kill(os.getpid(), signum)
        return real_step(state, batch, cfg, d)

    monkeypatch.setattr(loop, "train_step", signalling)


@pytest.mark.parametrize("stop_at, kept", [(5, "step_00000005"), (6, None), (8, None)])
def test_a_stop_signal_saves_the_step_and_the_resumed_run_equals_the_uninterrupted(
        tmp_path, synthetic_shards, monkeypatch, stop_at: int, kept: str | None) -> None:
    """SIGTERM mid-step: the step finishes, is checkpointed (an interim checkpoint between regular ones; the
    regular one at an epoch's end or on the schedule), the run returns; resumed, it ends as the uninterrupted
    run, its checkpoints the same (the interim one removed by the next regular save)."""
    kw = {"epochs": 2, "data.batch_size": 3, "adversarial.alpha": 2, "model.dropout": 0.1, "lm.frozen": True,
          "checkpoint_every": 4}  # 18 annotations / 3 = 6 steps an epoch: regular checkpoints 4, 6, 8, 12
    run(_cfg(tmp_path / "full", synthetic_shards, **kw))
    with monkeypatch.context() as m:
        _signal_during_step(m, stop_at)
        summary = run(_cfg(tmp_path / "cut", synthetic_shards, **kw))
    ckpts = lambda run_dir: sorted(p.name for p in (run_dir / "checkpoints").glob("step_*"))
    interim = tmp_path / "cut" / "checkpoints" / "interim"
    assert (summary["step"], summary["stopped_by"]) == (stop_at, "SIGTERM")
    assert read_checkpoint(tmp_path / "cut")["progress"]["step"] == stop_at
    assert (interim.read_text().split() if interim.exists() else None) == ([kept] if kept else None)
    assert len(_metrics(tmp_path / "cut")) == stop_at
    assert run(resolve_config(str(tmp_path / "cut"), {}, resume=True), resume=True)["stopped_by"] == ""
    drop = lambda ms: [{k: v for k, v in m.items() if k not in ("seconds", "steps_per_s")} for m in ms]
    assert drop(_metrics(tmp_path / "full")) == drop(_metrics(tmp_path / "cut"))
    a, b = read_checkpoint(tmp_path / "full")["model"], read_checkpoint(tmp_path / "cut")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert ckpts(tmp_path / "cut") == ckpts(tmp_path / "full") == [f"step_{s:08d}" for s in (4, 6, 8, 12)]
    assert not interim.exists()


def test_a_second_stop_signal_ends_the_process_at_once(monkeypatch) -> None:
    """The first Ctrl-C is a request; a second one (later than a repeat of the same delivery) raises as usual,
    so a hung job can still be stopped; the handlers are restored."""
    from alfredmat.util import interrupt

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), interrupt.stop_requests() as request:
        told: list[int] = []
        request.listeners.append(told.append)
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)  # the same request delivered twice (a process group's signal)
        assert (request.name, told) == ("SIGINT", [signal.SIGINT])
        monkeypatch.setattr(interrupt, "SAME_REQUEST_S", 0.0)
        os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before


def test_cli_train_stopped_by_a_signal_says_how_to_continue(tmp_path, synthetic_shards, monkeypatch) -> None:
    _signal_during_step(monkeypatch, 2)
    result = _cli("--shards", str(synthetic_shards), "--out", str(tmp_path / "r"), "--lm", "tiny", "--epochs", "1",
                  "--perturb", "none", "--no-progress")
    assert result.exit_code == 128 + signal.SIGTERM, result.output
    assert "stopped by SIGTERM after step 2" in result.output and "--resume" in result.output


def test_a_longer_runs_checkpoint_at_epoch_e_is_an_e_epoch_runs_final(tmp_path, synthetic_shards) -> None:
    """Nothing but where to stop depends on `epochs` (data order, rates, dropout): the checkpoint at the end of
    epoch 1 of a 3-epoch run equals the final checkpoint of a 1-epoch run, weights and Adam state, MAT acting.
    The regime's seed-0 cells at the budget are the curve runs' checkpoints on this ground."""
    kw = {"data.batch_size": 3, "adversarial.alpha": 2, "model.dropout": 0.1, "lm.tiny.dropout": 0.1,
          "checkpoint_every": 3}  # 18 annotations / 3 = 6 steps an epoch
    run(_cfg(tmp_path / "long", synthetic_shards, epochs=3, **kw))
    run(_cfg(tmp_path / "short", synthetic_shards, epochs=1, **kw))
    long = read_checkpoint(tmp_path / "long" / "checkpoints" / "step_00000006")
    short = read_checkpoint(tmp_path / "short")
    assert short["progress"] == long["progress"] == {"step": 6, "epoch": 1, "batch_in_epoch": 0}
    assert all(torch.equal(long["model"][k], short["model"][k]) for k in short["model"])
    flat = lambda opt: [v for st in opt["state"].values() for v in st.values() if torch.is_tensor(v)]
    assert all(torch.equal(a, b) for a, b in zip(flat(long["optimizer"]), flat(short["optimizer"])))


def test_checkpoint_rebuilds_model_alone(tmp_path, synthetic_shards) -> None:
    run(_cfg(tmp_path / "r", synthetic_shards, max_steps=2, **{"adversarial.perturb": ()}))
    saved = tomllib.loads((tmp_path / "r" / "config.toml").read_text())
    assert saved["adversarial"]["perturb"] == [] and saved["record"]["torch"] == torch.__version__
    assert (tmp_path / "r" / "lm" / "tokenizer.json").is_file()
    loaded = load_checkpoint(tmp_path / "r")
    assert loaded.step == 2 and loaded.config.max_steps == 2 and not loaded.model.training
    ref = read_checkpoint(tmp_path / "r")["model"]
    assert all(torch.equal(v, ref[k]) for k, v in loaded.model.state_dict().items())
    pred = load_predictor(tmp_path / "r" / "checkpoints" / "step_00000002")
    assert pred.tokenizer(["put the mug on the table"])["input_ids"] == loaded.tokenizer(
        ["put the mug on the table"])["input_ids"]


def test_refuses_a_non_empty_run_dir(tmp_path, synthetic_shards) -> None:
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "x").write_text("")
    with pytest.raises(FileExistsError, match="--resume"):
        run(_cfg(tmp_path / "r", synthetic_shards))


def _cli(*args: str):
    return CliRunner().invoke(app, ["train", *args])


def test_cli_trains_with_a_config_file(tmp_path, synthetic_shards) -> None:
    file = tmp_path / "small.toml"
    file.write_text("[model]\nunet_channels = 8\nunet_up_channels = 8\n[lm.tiny]\nhidden = 32\nlayers = 1\n")
    res = _cli("--out", str(tmp_path / "r"), "--shards", str(synthetic_shards), "--lm", "tiny", "--max-steps", "2",
               "--perturb", "l,s", "--alpha", "2", "--adv-optimizer", "villa", "--config", str(file), "--no-progress")
    assert res.exit_code == 0, res.output
    saved = tomllib.loads((tmp_path / "r" / "config.toml").read_text())
    assert saved["adversarial"]["perturb"] == ["l", "s"] and saved["adversarial"]["optimizer"] == "villa"
    assert saved["model"]["unet_channels"] == 8 and saved["lm"]["tiny"]["hidden"] == 32
    assert len(_metrics(tmp_path / "r")) == 2
    assert {"kl", "adv_gain", "delta_ratio_l", "delta_ratio_g", "delta_ratio_s"} <= set(_metrics(tmp_path / "r")[0])
    assert _metrics(tmp_path / "r")[0]["delta_ratio_g"] == 0.0 and _metrics(tmp_path / "r")[0]["delta_ratio_s"] > 0
    res = _cli("--out", str(tmp_path / "r"), "--resume", "--max-steps", "3")  # saved config + one override
    assert res.exit_code == 0, res.output
    assert [m["step"] for m in _metrics(tmp_path / "r")] == [1, 2, 3]
    assert tomllib.loads((tmp_path / "r" / "config.toml").read_text())["max_steps"] == 3


def test_cli_help_ends_with_examples() -> None:
    for args in (["train", "--help"], ["bench", "train", "--help"]):
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 0 and "alfredmat" in res.output.split("Example")[-1]


@pytest.mark.parametrize("args,code,needle", [
    (["--perturb", "l,x"], 2, "unknown perturbation"),
    (["--alpha", "0"], 2, "--alpha"),
    (["--adv-optimizer", "adam"], 2, "adv-optimizer"),
    (["--step", "unit"], 2, "--step"),
    (["--epsilon-ratio", "0", "--lm", "tiny"], 2, "epsilon_ratio must be > 0"),
    (["--adv-optimizer", "rdrop", "--adv-impl", "fused", "--lm", "tiny"], 2, "rdrop needs impl naive"),
])
def test_cli_bad_options(tmp_path, synthetic_shards, args: list[str], code: int, needle: str) -> None:
    res = _cli("--out", str(tmp_path / "r"), "--shards", str(synthetic_shards), *args)
    assert res.exit_code == code and needle in res.output and "Traceback" not in res.output
    assert not (tmp_path / "r").exists()


def test_cli_bad_inputs_are_one_line(tmp_path, synthetic_shards) -> None:
    from alfredmat.model.synthetic import write_synthetic_split

    old = write_synthetic_split(tmp_path / "old", n_trajectories=2, format_version="1.0")
    cases = [(["--shards", str(old), "--lm", "tiny"], "format 1.0"),
             (["--shards", str(synthetic_shards)], "--lm tiny"),  # bert-base-uncased is not cached here
             (["--shards", str(synthetic_shards), "--lm", str(tmp_path / "no_lm")], "--lm PATH")]
    for args, needle in cases:
        res = _cli("--out", str(tmp_path / "r"), *args)
        lines = res.output.strip().splitlines()
        assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("Error: ") and needle in lines[0]
        assert not (tmp_path / "r").exists()


def test_config_of_a_run_before_the_step_setting_still_reads() -> None:
    from alfredmat.train import config_from_dict

    old = {"adversarial": {"literal_step": True, "epsilon": 1.0}}
    assert config_from_dict(old).adversarial.step == "literal" and config_from_dict(old).adversarial.epsilon == 1.0
    assert config_from_dict({"adversarial": {"literal_step": False}}).adversarial.step == "scaled"
