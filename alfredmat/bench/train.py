"""`alfredmat bench train`: the cost of a MAT step against a clean step, measured in one run.

    alfredmat bench train --json

Times a full training step as `alfredmat train` runs it (zero_grad, the passes, fused Adam step) on one 10-subgoal episode
with a BERT-base-sized language model (random weights from `BertConfig()` defaults; nothing is
downloaded), for the clean HLSM step, MAT α=7 with the fused implementation and MAT α=7 naive. In the
same run, `cpu` times the configuration of the CPU experiments: `--lm tiny` and `--lm minilm` (random
weights of the same shapes), a batch of 4 episodes of real size, clean and MAT α=7 fused; `headline` times
the recipe of the CPU experiments (`--lm minilm --lm-frozen --batch-size 4`), HLSM and MAT, in steps/s.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict

import numpy as np
import torch
from transformers import AutoModel, BertConfig

from alfredmat.adversarial import AdversarialConfig, adversarial_step
from alfredmat.alfred.vocab import NUM_CLASSES
from alfredmat.bench.config import BenchTrainConfig  # defined there (torch-free); imported from here too
from alfredmat.model import Batch, Collator, EpisodeSample, ModelConfig, SubgoalModel
from alfredmat.model.features import NUM_BEV_CHANNELS, NUM_CELLS, NUM_TYPES
from alfredmat.train import OptimConfig, make_optimizer
from alfredmat.util.memory import keep_freed_memory
from alfredmat.util.provenance import cpu as provenance_cpu


class _IdsTokenizer:
    """A stand-in tokenizer that returns fixed random ids, so no vocabulary is needed."""

    def __init__(self, tokens: int, vocab: int, rng: np.random.Generator) -> None:
        self.ids = torch.from_numpy(rng.integers(1000, vocab, size=tokens))

    def __call__(self, texts, **_) -> dict[str, torch.Tensor]:
        ids = self.ids.expand(len(texts), -1).clone()
        return {"input_ids": ids, "attention_mask": torch.ones_like(ids)}


def synthetic_batch(cfg: BenchTrainConfig, episodes: int = 1, steps: int | None = None, tokens: int | None = None,
                    vocab: int = BertConfig().vocab_size) -> Batch:
    """`episodes` random but well-formed episodes of `steps` subgoals (default cfg.steps, cfg.tokens)."""
    rng = np.random.default_rng(cfg.seed)
    t = steps or cfg.steps
    samples = []
    for _ in range(episodes):
        target = np.zeros((t, NUM_CELLS), dtype=np.float32)
        target[np.arange(t), rng.integers(0, NUM_CELLS, size=t)] = 1.0
        has_mask = np.ones(t, dtype=np.float32)
        if t > 1:  # the last subgoal of an ALFRED demo is Stop, which has no mask label
            target[-1], has_mask[-1] = 0.0, 0.0
        samples.append(EpisodeSample(
            text="bench", types=rng.integers(0, NUM_TYPES, size=t), args=rng.integers(1, NUM_CLASSES, size=t),
            state=(rng.random((t, 2 * NUM_CLASSES)) < 0.1).astype(np.float32),
            bev=rng.random((t, NUM_BEV_CHANNELS, NUM_CELLS)) < 0.05, mask_target=target,
            has_mask=has_mask))
    return Collator(_IdsTokenizer(tokens or cfg.tokens, vocab, rng))(samples)


# The CPU experiments' language models, as shapes (`--lm tiny`: TinyLMConfig; `--lm minilm`: all-MiniLM-L6-v2).
CPU_LMS = {
    "tiny": BertConfig(vocab_size=2000, hidden_size=128, num_hidden_layers=2, num_attention_heads=2,
                       intermediate_size=256, max_position_embeddings=64),
    "minilm": BertConfig(vocab_size=30522, hidden_size=384, num_hidden_layers=6, num_attention_heads=12,
                         intermediate_size=1536, max_position_embeddings=512),
}


def run_cpu_configs(cfg: BenchTrainConfig) -> dict:
    """clean and MAT α=7 fused steps for each CPU language model on a batch of real-sized episodes."""
    out = {}
    for name, lm_cfg in CPU_LMS.items():
        torch.manual_seed(cfg.seed)
        model = SubgoalModel(ModelConfig(), AutoModel.from_config(lm_cfg)).train()
        batch = synthetic_batch(cfg, cfg.cpu_episodes, cfg.cpu_steps, cfg.cpu_tokens, lm_cfg.vocab_size)
        variants = {"clean": AdversarialConfig(perturb=()), "mat_fused": AdversarialConfig(alpha=cfg.alpha)}
        times = _measure(model, batch, variants, {k: cfg.repeats for k in variants})
        med = {k: statistics.median(v) for k, v in times.items()}
        out[name] = {"clean_ms": round(med["clean"], 1), "mat_fused_ms": round(med["mat_fused"], 1),
                     "fused_over_clean": round(med["mat_fused"] / med["clean"], 3),
                     "lm_parameters": sum(p.numel() for p in model.lm_parameters())}
    return {**out, "episodes": cfg.cpu_episodes, "steps_per_episode": cfg.cpu_steps, "tokens": cfg.cpu_tokens}


def run_headline(cfg: BenchTrainConfig) -> dict:
    """The recipe of the CPU experiments (`--lm minilm --lm-frozen --batch-size 4`): HLSM and MAT (l, g, s)
    α=7 steps on 4 real-sized episodes, MiniLM's shapes with random weights, frozen. The LM's cache of
    instruction embeddings is emptied before every step, so each step pays the LM forward on its 4 new
    instructions, as in a run's first epoch (the Table 3 budget is 0.38 of one)."""
    torch.manual_seed(cfg.seed)
    lm_cfg = CPU_LMS["minilm"]
    model = SubgoalModel(ModelConfig(lm_frozen=True), AutoModel.from_config(lm_cfg)).train()
    batch = synthetic_batch(cfg, cfg.cpu_episodes, cfg.cpu_steps, cfg.cpu_tokens, lm_cfg.vocab_size)
    variants = {"hlsm": AdversarialConfig(perturb=()), "mat": AdversarialConfig(alpha=cfg.alpha)}
    times = _measure(model, batch, variants, {k: cfg.repeats for k in variants}, before=model.language._cache.clear)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"hlsm_ms": round(med["hlsm"], 1), "mat_ms": round(med["mat"], 1),
            "hlsm_steps_per_s": round(1000 / med["hlsm"], 3), "mat_steps_per_s": round(1000 / med["mat"], 3),
            "mat_over_hlsm": round(med["mat"] / med["hlsm"], 3), "episodes": cfg.cpu_episodes,
            "steps_per_episode": cfg.cpu_steps, "tokens": cfg.cpu_tokens, "rounds": cfg.repeats}


def _timed_step(model: SubgoalModel, batch: Batch, adv: AdversarialConfig, opt: torch.optim.Optimizer,
                before=None) -> float:
    """Wall time in ms of one full training step, as train.train_step does it (`before` runs untimed first)."""
    if before is not None:
        before()
    start = time.perf_counter()
    opt.zero_grad(set_to_none=False)
    adversarial_step(model, batch, adv)
    opt.step()
    return (time.perf_counter() - start) * 1000


def _measure(model: SubgoalModel, batch: Batch, variants: dict[str, AdversarialConfig], rounds: dict[str, int],
             before=None) -> dict[str, list[float]]:
    """Interleaved rounds (so background load hits every variant alike) after one untimed warm-up each."""
    opt = make_optimizer(model, OptimConfig())
    times: dict[str, list[float]] = {k: [] for k in variants}
    for adv in variants.values():
        _timed_step(model, batch, adv, opt, before)
    for r in range(max(rounds.values())):
        for name, adv in variants.items():
            if r < rounds[name]:
                times[name].append(_timed_step(model, batch, adv, opt, before))
    return times


def _load() -> float | None:
    """The 1-minute load average when the run ends (the figures depend on what else the machine runs)."""
    import os

    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None


def run(cfg: BenchTrainConfig) -> dict:
    """Measure the three variants; returns the figures (ms) and their ratios."""
    keep_freed_memory()  # as `alfredmat train` runs
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    model = SubgoalModel(ModelConfig(), AutoModel.from_config(BertConfig())).train()
    batch = synthetic_batch(cfg)
    variants = {"clean": AdversarialConfig(perturb=()), "mat_fused": AdversarialConfig(alpha=cfg.alpha),
                "mat_naive": AdversarialConfig(alpha=cfg.alpha, impl="naive")}
    times = _measure(model, batch, variants, {"clean": cfg.repeats, "mat_fused": cfg.repeats,
                                              "mat_naive": cfg.naive_repeats})
    med = {k: statistics.median(v) for k, v in times.items()}
    return {**{f"{k}_ms": round(v, 1) for k, v in med.items()},
            **{f"{k}_min_ms": round(min(v), 1) for k, v in times.items()},
            "fused_over_clean": round(med["mat_fused"] / med["clean"], 3),
            "naive_over_fused": round(med["mat_naive"] / med["mat_fused"], 3),
            "lm_parameters": sum(p.numel() for p in model.lm_parameters()),
            "other_parameters": sum(p.numel() for p in model.other_parameters()),
            "cpu": run_cpu_configs(cfg), "headline": run_headline(cfg), "load_1min": _load(), "threads": torch.get_num_threads(), "device": "cpu",
            "machine": provenance_cpu(), "config": asdict(cfg)}
