"""`alfredmat train`: the HLSM subgoal model with MAT (or a baseline) on preprocessed shards.

    alfredmat train --shards shards/train --out runs/mat --lm tiny --perturb l,g,s --alpha 7

Single process or `torchrun --nproc_per_node N -m alfredmat train ...` (gloo on CPU, nccl on GPU).
The run directory holds config.toml (written before training starts), metrics.jsonl (one object per
step), the tiny LM's tokenizer under lm/, and checkpoints/step_NNNNNNNN/checkpoint.pt with a `last`
pointer. Checkpoints are self-describing: `load_checkpoint` rebuilds model and tokenizer from one file.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from alfredmat.adversarial import AdversarialConfig, StepResult, adversarial_step
from alfredmat.model import Batch, Collator, EpisodeDataset, ModelConfig, SubgoalModel, load_split
from alfredmat.model.language import (
    TinyLMConfig,
    lm_config_to_dict,
    lm_from_config_dict,
    resolve_language_model,
    tokenizer_from_state,
    tokenizer_to_state,
)
from alfredmat.model.predict import SubgoalPredictor
from alfredmat.util.io import atomic_path, atomic_write_text

CHECKPOINT_FORMAT = "alfredmat-checkpoint/1"


# --- configuration ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DataConfig:
    """Training data.

    Attributes:
        shards: the split directory (manifest.json + Parquet shards).
        limit_episodes: use only the first N episodes (0 = all), for quick checks.
        batch_size: episodes per optimiser step, over all ranks (the paper: 1).
        workers: DataLoader worker processes per rank.
    """

    shards: str = ""
    limit_episodes: int = 0
    batch_size: int = 1
    workers: int = 0

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.limit_episodes < 0 or self.workers < 0:
            raise ValueError(f"DataConfig: batch_size must be >= 1 and limit_episodes, workers >= 0, got {self}")


@dataclass(frozen=True)
class LMSettings:
    """Which language model: `bert-base-uncased` (local cache only), `tiny`, or a local path."""

    name: str = "bert-base-uncased"
    frozen: bool = False
    tiny: TinyLMConfig = field(default_factory=TinyLMConfig)


@dataclass(frozen=True)
class OptimConfig:
    """Adam with two parameter groups (HLSM): the LM with warm-up and linear decay, the rest constant.

    Attributes:
        lr: learning rate outside the LM.
        lm_lr: peak LM learning rate.
        lm_warmup_steps: linear warm-up of the LM rate from 0.
        lm_decay_steps: linear decay to 0 after the warm-up (then 0).
        weight_decay: Adam weight decay (HLSM: 1e-9).
        beta1, beta2: Adam betas.
    """

    lr: float = 5e-5
    lm_lr: float = 2e-5
    lm_warmup_steps: int = 30_000
    lm_decay_steps: int = 50_000
    weight_decay: float = 1e-9
    beta1: float = 0.9
    beta2: float = 0.999

    def __post_init__(self) -> None:
        if self.lr < 0 or self.lm_lr < 0 or self.lm_warmup_steps < 0 or self.lm_decay_steps < 0:
            raise ValueError(f"OptimConfig: rates and step counts must be >= 0, got {self}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as config.toml and in every checkpoint).

    Attributes:
        out: run directory.
        epochs: passes over the data (the paper: 6).
        seed: seeds the model init, data order and dropout.
        max_steps: stop after this many optimiser steps in total (0 = run all epochs).
        checkpoint_every: also checkpoint every N steps (0 = only at the end of each epoch).
        device: cpu | cuda | auto.
        bf16: bf16 autocast on CUDA.
        progress: show a progress bar.
    """

    out: str = ""
    data: DataConfig = field(default_factory=DataConfig)
    lm: LMSettings = field(default_factory=LMSettings)
    model: ModelConfig = field(default_factory=ModelConfig)
    adversarial: AdversarialConfig = field(default_factory=AdversarialConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    epochs: int = 6
    seed: int = 0
    max_steps: int = 0
    checkpoint_every: int = 0
    device: str = "auto"
    bf16: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.max_steps < 0 or self.checkpoint_every < 0:
            raise ValueError(f"TrainConfig: epochs must be >= 1, max_steps and checkpoint_every >= 0 "
                             f"(got {self.epochs}, {self.max_steps}, {self.checkpoint_every})")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"TrainConfig.device must be auto, cpu or cuda, got {self.device!r}")
        object.__setattr__(self, "model", replace(self.model, lm_frozen=self.lm.frozen))  # one source of truth

    def to_dict(self) -> dict:
        """Nested plain dict (TOML-ready: no None values)."""
        d = asdict(self)
        d["adversarial"] = self.adversarial.to_dict()
        return d


_SECTIONS = {"data": DataConfig, "lm": LMSettings, "model": ModelConfig, "adversarial": AdversarialConfig,
             "optim": OptimConfig}


def _build(cls: type, data: dict, where: str) -> Any:
    """A (nested) config dataclass from a dict; unknown keys are an error naming them."""
    names = {f.name: f for f in fields(cls)}
    legacy = {"literal_step"} if cls is AdversarialConfig else set()
    unknown = sorted(set(data) - set(names) - legacy)
    if unknown:
        raise ValueError(f"unknown setting(s) {', '.join(where + k for k in unknown)}")
    kwargs = {}
    for k, v in data.items():
        sub = _SECTIONS.get(k) if cls is TrainConfig else (TinyLMConfig if (cls, k) == (LMSettings, "tiny") else None)
        kwargs[k] = _build(sub, v, f"{where}{k}.") if sub and isinstance(v, dict) else v
    if cls is AdversarialConfig and isinstance(kwargs.get("perturb"), list):
        kwargs["perturb"] = tuple(kwargs["perturb"])  # TOML lists; strings ("l,g,s", "none") parse later
    if cls is AdversarialConfig and "literal_step" in kwargs:  # config.toml of runs before `step` existed
        kwargs.setdefault("step", "literal" if kwargs.pop("literal_step") else "scaled")
    return cls(**kwargs)


def config_from_dict(data: dict) -> TrainConfig:
    """TrainConfig from its to_dict() form (e.g. a config.toml)."""
    return _build(TrainConfig, data, "")


def _merge(base: dict, overrides: dict[str, Any]) -> dict:
    """Apply dotted-key overrides ('adversarial.alpha': 3) to a nested dict."""
    out = json.loads(json.dumps(base))
    for key, value in overrides.items():
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return out


def resolve_config(out: str, overrides: dict[str, Any], config_file: str | None = None,
                   resume: bool = False) -> TrainConfig:
    """Defaults (or the run's saved config.toml on resume), then `config_file`, then explicit overrides."""
    import tomllib

    base = TrainConfig().to_dict()
    if resume:
        saved = Path(out) / "config.toml"
        if not saved.is_file():
            raise FileNotFoundError(f"cannot resume: {saved} does not exist")
        base = tomllib.loads(saved.read_text())
        base.pop("record", None)
    if config_file:
        base = _merge(base, _flatten(tomllib.loads(Path(config_file).read_text())))
    return config_from_dict(_merge(base, {**overrides, "out": out}))


def _flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    """Nested dict → dotted keys (so a config file can set only some fields of a section)."""
    flat: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict) and k != "record":
            flat.update(_flatten(v, f"{prefix}{k}."))
        elif k != "record":
            flat[prefix + k] = v
    return flat


# --- distributed ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dist:
    """This process's place in the job."""

    rank: int = 0
    world: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        """Rank 0 writes the run directory."""
        return self.rank == 0


def setup_distributed(device: str) -> Dist:
    """Join the torchrun process group when WORLD_SIZE > 1 (nccl on CUDA, gloo on CPU)."""
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda requested but CUDA is not available")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = torch.device(f"cuda:{local}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo")
    return Dist(rank, world, dev)


def allreduce_gradients(params: list[torch.nn.Parameter], world: int) -> None:
    """Average gradients over ranks in one flat buffer.

    Used instead of the DDP wrapper because the MAT step runs several backward passes per forward,
    which DDP's reducer does not support; the result is the same data-parallel average.
    """
    if world == 1:
        return
    grads = [p.grad for p in params if p.grad is not None]
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world
    offset = 0
    for g in grads:
        g.copy_(flat[offset: offset + g.numel()].view_as(g))
        offset += g.numel()


def _broadcast_parameters(model: torch.nn.Module, world: int) -> None:
    """Rank 0's initial weights everywhere (they are seeded alike; this makes it certain)."""
    if world > 1:
        for t in list(model.parameters()) + list(model.buffers()):
            dist.broadcast(t.data, 0)


def _mean_over_ranks(values: dict[str, float], d: Dist) -> dict[str, float]:
    """Average logged scalars over ranks."""
    if d.world == 1:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64, device=d.device)
    dist.all_reduce(t)
    return dict(zip(values, (t / d.world).tolist()))


# --- the run directory ----------------------------------------------------------------------------
def _git(*args: str) -> str:
    """Output of a read-only git command in the source tree ('' when unavailable)."""
    try:
        return subprocess.run(["git", *args], cwd=Path(__file__).parent, capture_output=True, text=True,
                              timeout=10, check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _record() -> dict:
    """Provenance written next to the config: command, commit, dirty diff summary, versions."""
    import transformers

    return {"argv": " ".join(sys.argv), "git_commit": _git("rev-parse", "HEAD"),
            "git_dirty": _git("status", "--porcelain", "--untracked-files=no"), "python": sys.version.split()[0],
            "torch": torch.__version__, "transformers": transformers.__version__, "numpy": np.__version__}


def check_run_dir(cfg: TrainConfig, resume: bool) -> Path:
    """Refuse a non-empty run directory unless resuming (checked before any expensive work)."""
    out = Path(cfg.out)
    if not resume and out.exists() and any(out.iterdir()):
        raise FileExistsError(f"run directory {out} exists and is not empty; pass --resume to continue it")
    return out


def write_record(cfg: TrainConfig) -> None:
    """config.toml (every setting plus a [record] of provenance), written before training starts."""
    import tomli_w

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.toml", tomli_w.dumps({**cfg.to_dict(), "record": _record()}))


# --- setup ------------------------------------------------------------------------------------------------
@dataclass
class TrainState:
    """What the loop mutates; all of it goes into a checkpoint."""

    model: SubgoalModel
    tokenizer: Any
    optimizer: torch.optim.Optimizer
    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0


def save_tiny_lm(lm: torch.nn.Module, tokenizer: Any, run_dir: Path) -> None:
    """Keep the `--lm tiny` tokenizer and LM config with the run (they are in every checkpoint too)."""
    (run_dir / "lm").mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "lm" / "tokenizer.json", tokenizer.backend_tokenizer.to_str())
    atomic_write_text(run_dir / "lm" / "config.json", lm.config.to_json_string())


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


# --- checkpoints ----------------------------------------------------------------------------------------
def _rng_state(d: Dist) -> list[torch.Tensor]:
    """Every rank's torch RNG state (CPU, and CUDA where used), gathered on all ranks."""
    mine = torch.get_rng_state()
    if d.device.type == "cuda":
        mine = torch.cat([mine, torch.cuda.get_rng_state(d.device)])
    if d.world == 1:
        return [mine]
    gathered: list[Any] = [None] * d.world
    dist.all_gather_object(gathered, mine)
    return gathered


def _set_rng_state(states: list[torch.Tensor], d: Dist) -> None:
    """Restore this rank's RNG state from a checkpoint."""
    state = states[d.rank]
    cpu_len = torch.get_rng_state().numel()
    torch.set_rng_state(state[:cpu_len])
    if d.device.type == "cuda" and state.numel() > cpu_len:
        torch.cuda.set_rng_state(state[cpu_len:], d.device)


def checkpoint_payload(state: TrainState, cfg: TrainConfig, rng: list[torch.Tensor]) -> dict:
    """The self-describing checkpoint: model + LM config, tokenizer, run config, progress, optimiser, RNG."""
    return {"format": CHECKPOINT_FORMAT, "model_config": state.model.cfg.to_dict(),
            "lm_config": lm_config_to_dict(state.model.language.lm), "tokenizer": tokenizer_to_state(state.tokenizer),
            "run_config": cfg.to_dict(), "model": state.model.state_dict(), "optimizer": state.optimizer.state_dict(),
            "progress": {"step": state.step, "epoch": state.epoch, "batch_in_epoch": state.batch_in_epoch},
            "rng": rng}


def save_checkpoint(state: TrainState, cfg: TrainConfig, d: Dist) -> Path | None:
    """Rank 0 writes checkpoints/step_NNNNNNNN/checkpoint.pt then the `last` pointer, each atomically."""
    rng = _rng_state(d)
    if not d.main:
        return None
    name = f"step_{state.step:08d}"
    path = Path(cfg.out) / "checkpoints" / name / "checkpoint.pt"
    with atomic_path(path) as tmp:
        torch.save(checkpoint_payload(state, cfg, rng), tmp)
    atomic_write_text(Path(cfg.out) / "checkpoints" / "last", name + "\n")
    return path


def resolve_checkpoint(path: str | Path) -> Path:
    """A run dir (→ its `last` checkpoint), a step dir, or a checkpoint file → the file."""
    path = Path(path)
    if path.is_dir() and (path / "checkpoints" / "last").is_file():
        path = path / "checkpoints" / (path / "checkpoints" / "last").read_text().strip()
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    return path


def read_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> dict:
    """Load a checkpoint file safely (weights_only=True) and check its format tag."""
    payload = torch.load(resolve_checkpoint(path), map_location=device, weights_only=True)
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an alfredmat checkpoint (format {payload.get('format')!r})")
    return payload


@dataclass
class LoadedCheckpoint:
    """A model rebuilt from a checkpoint alone, with its tokenizer and configs."""

    model: SubgoalModel
    tokenizer: Any
    config: TrainConfig
    step: int


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> LoadedCheckpoint:
    """Rebuild the model (LM included) and tokenizer from a checkpoint; the model is in eval mode."""
    payload = read_checkpoint(path, device)
    model = SubgoalModel(ModelConfig.from_dict(payload["model_config"]), lm_from_config_dict(payload["lm_config"]))
    try:
        model.load_state_dict(payload["model"])
    except RuntimeError as err:
        raise ValueError(f"{path}: weights do not fit this alfredmat's model (written by another version?): "
                         f"{str(err).splitlines()[1].strip()}") from None
    return LoadedCheckpoint(model.to(device).eval(), tokenizer_from_state(payload["tokenizer"]),
                            config_from_dict(payload["run_config"]), int(payload["progress"]["step"]))


def load_predictor(path: str | Path, device: str | torch.device = "cpu") -> SubgoalPredictor:
    """The evaluator's entry point: checkpoint (run dir, step dir or file) → SubgoalPredictor."""
    loaded = load_checkpoint(path, device)
    return SubgoalPredictor(loaded.model, loaded.tokenizer, device)


# --- the loop -----------------------------------------------------------------------------------------------
class MetricsLog:
    """metrics.jsonl on rank 0: one object per step; on resume, lines past the checkpoint are dropped."""

    def __init__(self, run_dir: Path, d: Dist, resume_step: int | None) -> None:
        self.path = run_dir / "metrics.jsonl"
        self.enabled = d.main
        if self.enabled and resume_step is not None and self.path.exists():
            kept = [line for line in self.path.read_text().splitlines()
                    if line.strip() and json.loads(line)["step"] <= resume_step]
            atomic_write_text(self.path, "".join(line + "\n" for line in kept))

    def write(self, record: dict) -> None:
        """Append one record (flushed, so a crash loses at most the current line)."""
        if self.enabled:
            with self.path.open("a") as f:
                f.write(json.dumps(record) + "\n")


def _restore(payload: dict, d: Dist) -> tuple[SubgoalModel, Any, dict]:
    """Model, tokenizer and progress from a checkpoint payload (RNG restored too)."""
    model = SubgoalModel(ModelConfig.from_dict(payload["model_config"]), lm_from_config_dict(payload["lm_config"]))
    model.load_state_dict(payload["model"])
    _set_rng_state(payload["rng"], d)
    return model, tokenizer_from_state(payload["tokenizer"]), payload["progress"]


def load_inputs(cfg: TrainConfig, resume: bool) -> tuple[Any, dict | None, tuple | None]:
    """The split, and either the checkpoint to resume or a fresh (LM, tokenizer); fails early and clearly."""
    split = load_split(cfg.data.shards, cfg.data.limit_episodes or None)
    if resume and (Path(cfg.out) / "checkpoints" / "last").is_file():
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
        model, tokenizer, progress = _restore(payload, d)
    model.to(d.device).train()
    _broadcast_parameters(model, d.world if payload is None else 1)
    optimizer = make_optimizer(model, cfg.optim)
    if payload is not None:
        optimizer.load_state_dict(payload["optimizer"])
    return TrainState(model, tokenizer, optimizer, **progress)


def train_step(state: TrainState, batch: Batch, cfg: TrainConfig, d: Dist) -> dict:
    """One optimiser step: set rates, accumulate the (adversarial) gradients, average over ranks, Adam."""
    lrs = learning_rates(state.step, cfg.optim)
    for group in state.optimizer.param_groups:
        group["lr"] = lrs[group["name"]]
    state.optimizer.zero_grad(set_to_none=False)
    amp = torch.bfloat16 if d.device.type == "cuda" and cfg.bf16 else None
    result: StepResult = adversarial_step(state.model, batch, cfg.adversarial, amp)
    allreduce_gradients([p for g in state.optimizer.param_groups for p in g["params"]], d.world)
    state.optimizer.step()
    state.step += 1
    return {**asdict(result), "lr": lrs["rest"], "lm_lr": lrs["lm"]}


def _progress_bar(cfg: TrainConfig, d: Dist, total: int, done: int):
    """A rich progress bar on rank 0 (a no-op object otherwise)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from alfredmat.util.progress import RateColumn

    bar = Progress(TextColumn("train"), BarColumn(), MofNCompleteColumn(), TextColumn("loss {task.fields[loss]}"),
                   TextColumn("{task.fields[adv]}"), RateColumn("steps"), TimeRemainingColumn(),
                   console=Console(stderr=True), disable=not (cfg.progress and d.main), transient=False)
    task = bar.add_task("train", total=total, completed=done, loss="-", adv="")
    return bar, task


def adversarial_summary(metrics: dict) -> str:
    """The MAT diagnostics of one step, short enough for the progress bar."""
    ratios = "/".join(f"{metrics.get(f'delta_ratio_{k}', 0.0):.2g}" for k in "lgs")
    return f"kl {metrics.get('kl', 0.0):.2g} gain {metrics.get('adv_gain', 0.0):+.2g} δ/φ l/g/s {ratios}"


def _run_epoch(state: TrainState, ds: EpisodeDataset, cfg: TrainConfig, d: Dist, log: MetricsLog, bar) -> bool:
    """Train the rest of epoch state.epoch; returns False when max_steps stopped the run."""
    from torch.utils.data import DataLoader

    batches = epoch_batches(len(ds), cfg.data.batch_size, cfg.seed, state.epoch, d)
    # Own generator: creating a loader iterator draws a seed, which must not disturb the global RNG
    # (dropout), or a resumed run would diverge from the uninterrupted one.
    generator = torch.Generator().manual_seed(cfg.seed * 1000 + state.epoch)
    loader = DataLoader(ds, batch_sampler=batches[state.batch_in_epoch:], num_workers=cfg.data.workers,
                        collate_fn=Collator(state.tokenizer, state.model.cfg.max_text_len), generator=generator)
    for batch in loader:
        start = time.perf_counter()
        metrics = train_step(state, batch.to(d.device), cfg, d)
        state.batch_in_epoch += 1
        metrics = _mean_over_ranks(metrics, d)
        seconds = time.perf_counter() - start
        log.write({"step": state.step, "epoch": state.epoch, **metrics, "episodes": batch.num_episodes * d.world,
                   "seconds": round(seconds, 4), "steps_per_s": round(1.0 / max(seconds, 1e-9), 3)})
        bar[0].update(bar[1], advance=1, loss=f"{metrics['loss']:.3f}", adv=adversarial_summary(metrics))
        if cfg.max_steps and state.step >= cfg.max_steps:
            save_checkpoint(state, cfg, d)
            return False
        if cfg.checkpoint_every and state.step % cfg.checkpoint_every == 0:
            save_checkpoint(state, cfg, d)
    state.epoch, state.batch_in_epoch = state.epoch + 1, 0
    save_checkpoint(state, cfg, d)
    return True


def run(cfg: TrainConfig, resume: bool = False) -> dict:
    """Train per `cfg` (continuing the run's last checkpoint when `resume`); returns a summary."""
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
    state = setup(cfg, d, payload, fresh)
    ds = EpisodeDataset(split)
    log = MetricsLog(run_dir, d, state.step if resume else None)
    per_epoch = len(epoch_batches(len(ds), cfg.data.batch_size, cfg.seed, 0, d))
    total = cfg.epochs * per_epoch if not cfg.max_steps else min(cfg.max_steps, cfg.epochs * per_epoch)
    bar = _progress_bar(cfg, d, total, state.step)
    with bar[0]:
        while state.epoch < cfg.epochs and not (cfg.max_steps and state.step >= cfg.max_steps):
            if not _run_epoch(state, ds, cfg, d, log, bar):
                break
    return {"step": state.step, "epoch": state.epoch, "run_dir": str(run_dir),
            "checkpoint": str(resolve_checkpoint(run_dir)) if d.main else ""}
