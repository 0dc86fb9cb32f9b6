"""The library calls of `alfredmat bench gpu`'s plan (`Action.call`): a BERT-base-sized random LM to train with,
and the step timings on the device. Named in CALLS, so that the dry run binds each planned call to its signature."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def make_bert_base_lm(out: str) -> dict:
    """A BERT-base-sized LM with random weights (`BertConfig()`, seed 0; nothing downloaded) saved for `--lm OUT`.

    The tokenizer is all-MiniLM-L6-v2's, which is bert-base-uncased's vocabulary (30,522 = BertConfig's).
    """
    import torch
    from transformers import AutoModel, BertConfig

    from alfredmat.model.language import load_minilm

    torch.manual_seed(0)
    _, tokenizer = load_minilm()
    model = AutoModel.from_config(BertConfig())
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return {"parameters": sum(p.numel() for p in model.parameters()), "path": out}


def _lms() -> dict:
    """The LM shapes time_steps can build (bert-base: `BertConfig()`; tiny: the `--lm tiny` shape, for tests)."""
    from transformers import BertConfig

    from alfredmat.bench.train import CPU_LMS

    return {"bert-base": BertConfig(), "tiny": CPU_LMS["tiny"]}


LMS = ("bert-base", "tiny")


def time_steps(device: str = "cuda", lm: str = "bert-base", repeats: int = 5, naive_repeats: int = 2,
               alpha: int = 7, bf16: bool = True) -> dict:
    """Median ms of a full training step (zero_grad, passes, fused Adam) as `bench train`, on `device`.

    `bench train` times on CPU only; here the model and batch are on `device`, bf16 autocast is on as in
    `train` on CUDA, and the clock waits for the device (cuda.synchronize). Two untimed warm-ups each.
    """
    import torch
    from transformers import AutoModel

    from alfredmat.adversarial import AdversarialConfig, adversarial_step
    from alfredmat.bench.train import BenchTrainConfig, synthetic_batch
    from alfredmat.model import ModelConfig, SubgoalModel
    from alfredmat.train import OptimConfig, make_optimizer

    dev = torch.device(device)
    cfg = BenchTrainConfig(repeats=repeats, naive_repeats=naive_repeats, alpha=alpha)
    lm_cfg = _lms()[lm]
    torch.manual_seed(cfg.seed)
    model = SubgoalModel(ModelConfig(), AutoModel.from_config(lm_cfg)).to(dev).train()
    batch = synthetic_batch(cfg, vocab=lm_cfg.vocab_size).to(dev)
    amp = torch.bfloat16 if dev.type == "cuda" and bf16 else None
    opt = make_optimizer(model, OptimConfig())
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    variants = {"clean": AdversarialConfig(perturb=()), "mat_fused": AdversarialConfig(alpha=alpha),
                "mat_naive": AdversarialConfig(alpha=alpha, impl="naive")}
    rounds = {"clean": repeats, "mat_fused": repeats, "mat_naive": naive_repeats}

    def once(adv: AdversarialConfig) -> float:
        sync()
        start = time.perf_counter()
        opt.zero_grad(set_to_none=False)
        adversarial_step(model, batch, adv, amp)
        opt.step()
        sync()
        return (time.perf_counter() - start) * 1000

    for adv in variants.values():
        once(adv), once(adv)
    times: dict[str, list[float]] = {k: [] for k in variants}
    for r in range(max(rounds.values())):  # interleaved, as bench train
        for name, adv in variants.items():
            if r < rounds[name]:
                times[name].append(once(adv))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {**{f"{k}_ms": round(v, 2) for k, v in med.items()},
            "fused_over_clean": round(med["mat_fused"] / med["clean"], 3),
            "naive_over_fused": round(med["mat_naive"] / med["mat_fused"], 3),
            "device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu", "bf16": amp is not None,
            "lm": lm, "lm_parameters": sum(p.numel() for p in model.lm_parameters())}


CALLS: dict[str, Callable[..., dict]] = {"make_bert_base_lm": make_bert_base_lm, "time_steps": time_steps}
