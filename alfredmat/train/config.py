"""The training run's settings: the config dataclasses and their one loader (defaults, a TOML file,
dotted-key overrides). config.toml of a run is `TrainConfig.to_dict()` plus a [record] of provenance;
`config_from_dict` reads it back (and reads the config.toml of runs made before a setting existed).

Torch-free (the sections' own modules are: alfredmat/adversarial_config.py, alfredmat/model/config.py),
so that the command line generates `alfredmat train`'s options from these fields (alfredmat/cli_options.py)
without loading the model. Fields without an option are set with --config (`CONFIG_ONLY`, or a section's
`only`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Literal, get_args, get_type_hints

from alfredmat.adversarial_config import AdversarialConfig
from alfredmat.model.config import ModelConfig, TinyLMConfig
from alfredmat.util.errors import read_toml
from alfredmat.util.options import CONFIG_ONLY, flag

TrainDevice = Literal["auto", "cpu", "cuda"]
TRAIN_DEVICES: tuple[str, ...] = get_args(TrainDevice)


@dataclass(frozen=True)
class DataConfig:
    """Training data.

    Attributes:
        shards: the training split directory (manifest.json + Parquet shards).
        limit_episodes: use only the first N episodes (0 = all), for quick checks.
        batch_size: episodes per optimiser step, over all ranks (the paper: 1).
        workers: DataLoader worker processes per rank.
    """

    shards: str = ""
    limit_episodes: int = field(default=0, metadata=flag(min=0))
    batch_size: int = field(default=1, metadata=flag(min=1))
    workers: int = field(default=0, metadata=flag(min=0))

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.limit_episodes < 0 or self.workers < 0:
            raise ValueError(f"DataConfig: batch_size must be >= 1 and limit_episodes, workers >= 0, got {self}")


@dataclass(frozen=True)
class LMSettings:
    """Which language model, and whether it trains.

    Attributes:
        name: the language model: bert-base-uncased (local cache only), tiny (small BERT built offline),
            minilm (pretrained all-MiniLM-L6-v2, extra alfredmat[minilm]), or a local PATH.
        frozen: freeze the LM and cache the instruction embeddings.
        tiny: the size of `tiny` (alfredmat/model/config.py).
    """

    name: str = field(default="bert-base-uncased", metadata=flag(name="lm"))
    frozen: bool = field(default=False, metadata=flag(name="lm_frozen", decls=("--lm-frozen/--lm-trainable",)))
    tiny: TinyLMConfig = field(default_factory=TinyLMConfig, metadata=CONFIG_ONLY)


@dataclass(frozen=True)
class OptimConfig:
    """Adam with two parameter groups (HLSM): the LM with warm-up and linear decay, the rest constant.

    Attributes:
        lr: learning rate outside the LM.
        lm_lr: peak LM learning rate.
        lm_warmup_steps: LM warm-up steps (the LM rate rises linearly from 0).
        lm_decay_steps: LM linear-decay steps: to 0 after the warm-up (then 0).
        weight_decay: Adam weight decay (HLSM: 1e-9).
        beta1, beta2: Adam betas.
    """

    lr: float = 5e-5
    lm_lr: float = 2e-5
    lm_warmup_steps: int = field(default=30_000, metadata=flag(min=0))
    lm_decay_steps: int = field(default=50_000, metadata=flag(min=0))
    weight_decay: float = field(default=1e-9, metadata=CONFIG_ONLY)
    beta1: float = field(default=0.9, metadata=CONFIG_ONLY)
    beta2: float = field(default=0.999, metadata=CONFIG_ONLY)

    def __post_init__(self) -> None:
        if self.lr < 0 or self.lm_lr < 0 or self.lm_warmup_steps < 0 or self.lm_decay_steps < 0:
            raise ValueError(f"OptimConfig: rates and step counts must be >= 0, got {self}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as config.toml and in every checkpoint).

    Attributes:
        out: run directory; must be new or empty unless --resume.
        data: the training data.
        lm: the language model.
        model: the model's shape (a config file's); only lm_readout has an option.
        adversarial: MAT's perturbations.
        optim: the optimiser.
        epochs: passes over the data (the paper: 6).
        seed: seeds the model init, data order and dropout.
        max_steps: stop after N optimiser steps in total (0 = no limit: run all epochs).
        checkpoint_every: also checkpoint every N steps (0 = only at the end of each epoch).
        device: auto | cpu | cuda (bf16 autocast on cuda).
        bf16: bf16 autocast on CUDA.
        progress: show a progress bar.
    """

    out: str = field(default="", metadata=flag(default=...))  # the command line requires it
    data: DataConfig = field(default_factory=DataConfig)
    lm: LMSettings = field(default_factory=LMSettings)
    model: ModelConfig = field(default_factory=ModelConfig, metadata=flag(only=("lm_readout",)))
    adversarial: AdversarialConfig = field(default_factory=AdversarialConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    epochs: int = field(default=6, metadata=flag(min=1))
    seed: int = 0
    max_steps: int = field(default=0, metadata=flag(min=0))
    checkpoint_every: int = field(default=0, metadata=flag(min=0))
    device: TrainDevice = "auto"
    bf16: bool = field(default=True, metadata=CONFIG_ONLY)
    progress: bool = True

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.max_steps < 0 or self.checkpoint_every < 0:
            raise ValueError(f"TrainConfig: epochs must be >= 1, max_steps and checkpoint_every >= 0 "
                             f"(got {self.epochs}, {self.max_steps}, {self.checkpoint_every})")
        if self.device not in TRAIN_DEVICES:
            raise ValueError(f"TrainConfig.device must be auto, cpu or cuda, got {self.device!r}")
        object.__setattr__(self, "model", replace(self.model, lm_frozen=self.lm.frozen))  # one source of truth

    def to_dict(self) -> dict:
        """Nested plain dict (TOML-ready: no None values)."""
        d = asdict(self)
        d["adversarial"] = self.adversarial.to_dict()
        return d


def _upgrade(cls: type, data: dict) -> dict:
    """Settings renamed since: the config.toml of a run before `step` existed had `literal_step`."""
    if cls is AdversarialConfig and "literal_step" in data:
        data = dict(data)
        literal = data.pop("literal_step")
        data.setdefault("step", "literal" if literal else "scaled")
    return data


def _build(cls: type, data: dict, where: str) -> Any:
    """A (nested) config dataclass from a dict: a field whose type is a dataclass is a section (a TOML
    table); unknown keys are an error naming them."""
    data = _upgrade(cls, data)
    types = get_type_hints(cls)
    unknown = sorted(set(data) - {f.name for f in fields(cls)})
    if unknown:
        raise ValueError(f"unknown setting(s) {', '.join(where + k for k in unknown)}")
    kwargs = {k: _build(types[k], v, f"{where}{k}.") if is_dataclass(types[k]) and isinstance(v, dict) else v
              for k, v in data.items()}
    return cls(**kwargs)  # TOML lists and strings ("l,g,s", "none") of perturb parse in AdversarialConfig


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
    base = TrainConfig().to_dict()
    if resume:
        saved = Path(out) / "config.toml"
        if not saved.is_file():
            raise FileNotFoundError(f"cannot resume: {saved} does not exist")
        base = read_config_file(saved)
    if config_file:
        base = _merge(base, flatten(read_config_file(config_file)))
    return config_from_dict(_merge(base, {**overrides, "out": out}))


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A config file or a run's config.toml as a nested dict, without its [record] (provenance, not a
    setting). With `config_from_dict` the one reader of runs' settings: train's resume and the report."""
    data = read_toml(path)
    data.pop("record", None)
    return data


def flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    """Nested dict → dotted keys (so a config file can set only some fields of a section)."""
    flat: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict) and k != "record":
            flat.update(flatten(v, f"{prefix}{k}."))
        elif k != "record":
            flat[prefix + k] = v
    return flat
