"""The training loop: optimiser and learning-rate schedule, the seeded data order, one (adversarial)
step, epochs with checkpoints, and `run`, the job behind `alfredmat train`.

Exact resume: the data order is a function of (seed, epoch), the loader draws from its own generator,
and a checkpoint holds every rank's RNG state, so a resumed run repeats the uninterrupted one. A SIGTERM
or Ctrl-C stops the run after the step in progress with an interim checkpoint of that step
(`util/interrupt.py`), which the next regular checkpoint replaces.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from alfredmat.adversarial import StepResult, adversarial_step
from alfredmat.model import Batch, Collator, EpisodeDataset, SubgoalModel, load_split
from alfredmat.model.language import resolve_language_model, tokenizer_from_state
from alfredmat.train.checkpoint import (
    TrainState,
    has_checkpoint,
    model_from_payload,
    read_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)
from alfredmat.train.config import OptimConfig, TrainConfig
from alfredmat.train.dist import (
    Dist,
    allreduce_gradients,
    broadcast_parameters,
    mean_over_ranks,
    set_rng_state,
    setup_distributed,
    teardown_distributed,
)
from alfredmat.train.rundir import MetricsLog, check_run_dir, record_start, save_tiny_lm, write_record
from alfredmat.util.interrupt import StopRequest, stop_requests
from alfredmat.util.memory import keep_freed_memory
from alfredmat.util.progress import Bar, progress_bar


def make_optimizer(model: SubgoalModel, cfg: OptimConfig) -> torch.optim.Optimizer:
    """One Adam, two groups: [LM, rest]; learning rates are set each step by `learning_rates`.

    Adam is per-parameter, so one optimiser with two groups is HLSM's two optimisers. The fused kernel
    (CPU and CUDA) is ~4x faster than the default loop on a BERT-base-sized model.
    """
    groups = [{"params": model.lm_parameters(), "lr": cfg.lm_lr, "name": "lm"},
              {"params": model.other_parameters(), "lr": cfg.lr, "name": "rest"}]
    return torch.optim.Adam([g for g in groups if g["params"]], betas=(cfg.beta1, cfg.beta2),
                            weight_decay=cfg.weight_decay, fused=True)


def learning_rates(step: int, cfg: OptimConfig) -> dict[str, float]:
    """LM: linear warm-up over lm_warmup_steps, then linear decay to 0 over lm_decay_steps; rest: constant."""
    if step < cfg.lm_warmup_steps:
        lm = cfg.lm_lr * (step + 1) / cfg.lm_warmup_steps
    else:
        done = step - cfg.lm_warmup_steps
        lm = cfg.lm_lr * max(0.0, 1.0 - done / cfg.lm_decay_steps) if cfg.lm_decay_steps else cfg.lm_lr
    return {"lm": lm, "rest": cfg.lr}


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int, d: Dist) -> list[list[int]]:
    """This rank's episode indices for each global batch of an epoch (a seeded permutation per epoch).

    A global batch of B episodes is split B/world per rank; the last incomplete batch is dropped when
    several ranks share it, so that the rank average equals the global-batch mean.
    """
    order = np.random.default_rng([seed, epoch]).permutation(n)
    batches = [order[i: i + batch_size] for i in range(0, n, batch_size)]
    if d.world > 1 and batches and len(batches[-1]) < batch_size:
        batches = batches[:-1]
    return [sorted(int(i) for i in b[d.rank:: d.world]) for b in batches]


def load_inputs(cfg: TrainConfig, resume: bool) -> tuple[Any, dict | None, tuple | None]:
    """The split, and either the checkpoint to resume or a fresh (LM, tokenizer); fails early and clearly."""
    split = load_split(cfg.data.shards, cfg.data.limit_episodes or None)
    if resume and has_checkpoint(cfg.out):
        return split, read_checkpoint(cfg.out), None
    torch.manual_seed(cfg.seed)
    return split, None, resolve_language_model(cfg.lm.name, [e.text for e in split.episodes], cfg.lm.tiny)


def setup(cfg: TrainConfig, d: Dist, payload: dict | None, fresh: tuple | None) -> TrainState:
    """Model and optimiser, fresh (seeded alike on every rank) or from the checkpoint payload."""
    if payload is None:
        lm, tokenizer = fresh
        model = SubgoalModel(cfg.model, lm)
        progress = {"step": 0, "epoch": 0, "batch_in_epoch": 0}
        if d.rank:
            torch.manual_seed(cfg.seed + 1_000_003 * d.rank)  # distinct dropout per rank
    else:
        model = model_from_payload(payload, cfg.out)
        set_rng_state(payload["rng"], d)
        tokenizer, progress = tokenizer_from_state(payload["tokenizer"]), payload["progress"]
    model.to(d.device).train()
    broadcast_parameters(model, d.world if payload is None else 1)
    optimizer = make_optimizer(model, cfg.optim)
    if payload is not None:
        optimizer.load_state_dict(payload["optimizer"])
    return TrainState(model, tokenizer, optimizer, **progress)


def autocast_dtype(cfg: TrainConfig, d: Dist) -> torch.dtype | None:
    """bf16 for the encoders on CUDA when asked, else None (fp32)."""
    return torch.bfloat16 if d.device.type == "cuda" and cfg.bf16 else None


def replay_language_cache(state: TrainState, ds: EpisodeDataset, cfg: TrainConfig, d: Dist) -> int:
    """On resume, refill a frozen LM's instruction cache exactly as the uninterrupted run filled it.

    The cache keeps each instruction's vector as first computed, inside the first batch that held it, and
    the LM's arithmetic depends on that batch's padded length (by ~5e-7): vectors recomputed in a resumed
    run's later batches would differ, and so would the run (docs/training.md, "Exact resume with a frozen
    LM"). Replaying the batches already trained on, in their order and through the same tokenisation,
    gives the same cache bit for bit. Returns the batches replayed.
    """
    encoder = state.model.language
    if not encoder.frozen:
        return 0
    texts = [e.text for e in ds.split.episodes]
    tokenize = Collator(state.tokenizer, state.model.cfg.max_text_len).tokenize
    amp = autocast_dtype(cfg, d)
    replayed = 0
    for epoch in range(state.epoch + 1):
        batches = epoch_batches(len(ds), cfg.data.batch_size, cfg.seed, epoch, d)
        for indices in batches[: state.batch_in_epoch] if epoch == state.epoch else batches:
            batch_texts = [texts[i] for i in indices]
            if all(encoder.cached(text) for text in batch_texts):
                continue
            tok = tokenize(batch_texts)
            ids, mask = tok["input_ids"].to(d.device), tok["attention_mask"].to(d.device)
            with torch.autocast(device_type=d.device.type, dtype=amp) if amp else contextlib.nullcontext():
                encoder.remember(ids, mask, batch_texts)
            replayed += 1
    return replayed


def train_step(state: TrainState, batch: Batch, cfg: TrainConfig, d: Dist) -> dict:
    """One optimiser step: set rates, accumulate the (adversarial) gradients, average over ranks, Adam."""
    lrs = learning_rates(state.step, cfg.optim)
    for group in state.optimizer.param_groups:
        group["lr"] = lrs[group["name"]]
    state.optimizer.zero_grad(set_to_none=False)
    result: StepResult = adversarial_step(state.model, batch, cfg.adversarial, autocast_dtype(cfg, d))
    allreduce_gradients([p for g in state.optimizer.param_groups for p in g["params"]], d.world)
    state.optimizer.step()
    state.step += 1
    return {**asdict(result), "lr": lrs["rest"], "lm_lr": lrs["lm"]}


def adversarial_summary(metrics: dict) -> str:
    """The MAT diagnostics of one step, short enough for the progress bar."""
    ratios = "/".join(f"{metrics.get(f'delta_ratio_{k}', 0.0):.2g}" for k in "lgs")
    return f"kl {metrics.get('kl', 0.0):.2g} gain {metrics.get('adv_gain', 0.0):+.2g} δ/φ l/g/s {ratios}"


def stop_requested(request: StopRequest, d: Dist) -> bool:
    """Whether any rank was asked to stop (every rank must stop at the same step: a checkpoint gathers them)."""
    if d.world == 1:
        return request.signal is not None
    flag = torch.tensor([0.0 if request.signal is None else 1.0], device=d.device)
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return bool(flag.item())


def _run_epoch(state: TrainState, ds: EpisodeDataset, cfg: TrainConfig, d: Dist, log: MetricsLog, bar: Bar,
               request: StopRequest) -> str:
    """Train the rest of epoch state.epoch; returns what ended it: "epoch", "budget" (max_steps) or "stop"."""
    from torch.utils.data import DataLoader

    batches = epoch_batches(len(ds), cfg.data.batch_size, cfg.seed, state.epoch, d)
    # Own generator: creating a loader iterator draws a seed, which must not disturb the global RNG
    # (dropout), or a resumed run would diverge from the uninterrupted one.
    generator = torch.Generator().manual_seed(cfg.seed * 1000 + state.epoch)
    loader = DataLoader(ds, batch_sampler=batches[state.batch_in_epoch:], num_workers=cfg.data.workers,
                        collate_fn=Collator(state.tokenizer, state.model.cfg.max_text_len), generator=generator)
    ended = "epoch"
    for batch in loader:
        start = time.perf_counter()
        metrics = train_step(state, batch.to(d.device), cfg, d)
        state.batch_in_epoch += 1
        metrics = mean_over_ranks(metrics, d)
        seconds = time.perf_counter() - start
        log.write({"step": state.step, "epoch": state.epoch, **metrics, "episodes": batch.num_episodes * d.world,
                   "seconds": round(seconds, 4), "steps_per_s": round(1.0 / max(seconds, 1e-9), 3)})
        bar(1, loss=f"loss {metrics['loss']:.3f}", adv=adversarial_summary(metrics))
        if cfg.max_steps and state.step >= cfg.max_steps:
            save_checkpoint(state, cfg, d)
            return "budget"
        regular = bool(cfg.checkpoint_every) and state.step % cfg.checkpoint_every == 0
        if regular:
            save_checkpoint(state, cfg, d)
        if stop_requested(request, d):
            if state.batch_in_epoch == len(batches):  # the epoch's last step: the epoch's checkpoint below
                ended = "stop"
                break
            if not regular:
                save_checkpoint(state, cfg, d, interim=True)
            return "stop"
    state.epoch, state.batch_in_epoch = state.epoch + 1, 0
    save_checkpoint(state, cfg, d)
    return ended


def run(cfg: TrainConfig, resume: bool = False) -> dict:
    """Train per `cfg` (continuing the run's last checkpoint when `resume`); returns a summary, whose
    `stopped_by` names the signal that stopped the run early ("" when it ran to its budget)."""
    keep_freed_memory()
    d = setup_distributed(cfg.device)
    if cfg.data.batch_size % d.world:
        raise ValueError(f"--batch-size {cfg.data.batch_size} must be a multiple of the {d.world} ranks")
    run_dir = check_run_dir(cfg, resume)
    split, payload, fresh = load_inputs(cfg, resume)
    if d.main:
        write_record(cfg)  # on resume: the effective (saved + explicit) settings, with this command's record
    if d.main and fresh is not None and cfg.lm.name == "tiny":
        save_tiny_lm(*fresh, run_dir)
    if d.world > 1:
        dist.barrier()
    finished = False
    try:
        with stop_requests() as request:
            state = setup(cfg, d, payload, fresh)
            ended = train_epochs(cfg, d, state, EpisodeDataset(split), run_dir, payload is not None, resume, request)
        finished = True
    finally:
        teardown_distributed(d, finished)
    return {"step": state.step, "epoch": state.epoch, "run_dir": str(run_dir),
            "checkpoint": str(resolve_checkpoint(run_dir)) if d.main else "",
            "stopped_by": request.name if ended == "stop" else ""}


def train_epochs(cfg: TrainConfig, d: Dist, state: TrainState, ds: EpisodeDataset, run_dir: Path, restored: bool,
                 resume: bool, request: StopRequest) -> str:
    """Train from the state's step until the budget or a stop request; returns what ended it ("budget", "stop")."""
    if d.main and (warning := record_start(run_dir, state.step)):
        print(f"alfredmat: {warning}", file=sys.stderr, flush=True)
    if restored and (replayed := replay_language_cache(state, ds, cfg, d)) and d.main:
        print(f"alfredmat: resumed at step {state.step}: the frozen LM's instruction cache refilled from "
              f"the {replayed} batches that first held its instructions", flush=True)
    log = MetricsLog(run_dir, d, state.step if resume else None)
    per_epoch = len(epoch_batches(len(ds), cfg.data.batch_size, cfg.seed, 0, d))
    total = cfg.epochs * per_epoch if not cfg.max_steps else min(cfg.max_steps, cfg.epochs * per_epoch)
    ended = "budget"
    with progress_bar("train", total, "steps", enabled=cfg.progress and d.main, done=state.step,
                      fields={"loss": "loss -", "adv": ""}) as bar:
        while state.epoch < cfg.epochs and not (cfg.max_steps and state.step >= cfg.max_steps):
            ended = _run_epoch(state, ds, cfg, d, log, bar, request)
            if ended != "epoch":
                break
    return ended
