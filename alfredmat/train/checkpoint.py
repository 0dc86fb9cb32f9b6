"""Checkpoint I/O, in one place for train (save, resume), eval and viz (the predictor) and the benches.

A checkpoint is self-describing: checkpoints/step_NNNNNNNN/checkpoint.pt holds the model and LM
configs, the tokenizer, the run's config, the weights, the optimiser, the progress and every rank's RNG
state, so that `load_checkpoint` rebuilds model and tokenizer from the one file. The run directory's
`checkpoints/last` names the newest step. An interim checkpoint (a run stopped by a signal between its
regular checkpoints) is listed in `checkpoints/interim` and removed when the next regular one is written, so
that a run stopped and resumed keeps the checkpoints of the uninterrupted run, which learning curves read. Files load with `weights_only=True` (plain tensors and
containers only), and both files are written atomically.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from alfredmat.model import ModelConfig, SubgoalModel
from alfredmat.model.language import lm_config_to_dict, lm_from_config_dict, tokenizer_from_state, tokenizer_to_state
from alfredmat.model.predict import SubgoalPredictor
from alfredmat.train.config import TrainConfig, config_from_dict
from alfredmat.train.dist import Dist, rng_state
from alfredmat.util.errors import UnreadableFileError
from alfredmat.util.io import atomic_path, atomic_write_text

CHECKPOINT_FORMAT = "alfredmat-checkpoint/1"


@dataclass
class TrainState:
    """What the training loop mutates; all of it goes into a checkpoint."""

    model: SubgoalModel
    tokenizer: Any
    optimizer: torch.optim.Optimizer
    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0


def checkpoint_payload(state: TrainState, cfg: TrainConfig, rng: list[torch.Tensor]) -> dict:
    """The self-describing checkpoint: model + LM config, tokenizer, run config, progress, optimiser, RNG."""
    return {"format": CHECKPOINT_FORMAT, "model_config": state.model.cfg.to_dict(),
            "lm_config": lm_config_to_dict(state.model.language.lm), "tokenizer": tokenizer_to_state(state.tokenizer),
            "run_config": cfg.to_dict(), "model": state.model.state_dict(), "optimizer": state.optimizer.state_dict(),
            "progress": {"step": state.step, "epoch": state.epoch, "batch_in_epoch": state.batch_in_epoch},
            "rng": rng}


INTERIM_FILE = "interim"


def save_checkpoint(state: TrainState, cfg: TrainConfig, d: Dist, interim: bool = False) -> Path | None:
    """Rank 0 writes checkpoints/step_NNNNNNNN/checkpoint.pt then the `last` pointer, each atomically
    (every rank takes part: the RNG states are gathered). `interim`: a stop between regular checkpoints,
    recorded for removal by the next regular save."""
    rng = rng_state(d)
    if not d.main:
        return None
    name = f"step_{state.step:08d}"
    root = Path(cfg.out) / "checkpoints"
    path = root / name / "checkpoint.pt"
    with atomic_path(path) as tmp:
        torch.save(checkpoint_payload(state, cfg, rng), tmp)
    atomic_write_text(root / "last", name + "\n")
    earlier = interim_checkpoints(root)
    if interim:
        atomic_write_text(root / INTERIM_FILE, "".join(f"{n}\n" for n in sorted({*earlier, name})))
    elif earlier:
        for old in earlier - {name}:
            shutil.rmtree(root / old, ignore_errors=True)
        (root / INTERIM_FILE).unlink()
    return path


def interim_checkpoints(root: Path) -> set[str]:
    """Names of the interim checkpoints in a run's checkpoints/ directory."""
    file = root / INTERIM_FILE
    return set(file.read_text().split()) if file.is_file() else set()


def has_checkpoint(run_dir: str | Path) -> bool:
    """True when the run directory has a `last` checkpoint (a run to resume)."""
    return (Path(run_dir) / "checkpoints" / "last").is_file()


def resolve_checkpoint(path: str | Path) -> Path:
    """A run dir (→ its `last` checkpoint), a step dir, or a checkpoint file → the file."""
    path = Path(path)
    if path.is_dir() and has_checkpoint(path):
        path = path / "checkpoints" / (path / "checkpoints" / "last").read_text().strip()
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    return path


def read_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> dict:
    """Load a checkpoint file safely (weights_only=True) and check its format tag."""
    file = resolve_checkpoint(path)
    try:
        payload = torch.load(file, map_location=device, weights_only=True)
    except Exception as e:  # torch raises anything from EOFError to pickle's and zipfile's errors
        why = "empty file" if file.stat().st_size == 0 else (str(e).strip() or type(e).__name__).split(". ")[0]
        raise UnreadableFileError(file, f"not a readable checkpoint ({why.splitlines()[0][:120]}); a torn copy? "
                                        "train --resume from an earlier step, or retrain") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        fmt = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise UnreadableFileError(file, f"not an alfredmat checkpoint (format {fmt!r})")
    return payload


def model_from_payload(payload: dict, path: str | Path) -> SubgoalModel:
    """The model (LM included) of a checkpoint payload, on the CPU in training mode; weights that do not
    fit this alfredmat's model are a ValueError naming the first mismatch."""
    model = SubgoalModel(ModelConfig.from_dict(payload["model_config"]), lm_from_config_dict(payload["lm_config"]))
    try:
        model.load_state_dict(payload["model"])
    except RuntimeError as err:
        raise ValueError(f"{path}: weights do not fit this alfredmat's model (written by another version?): "
                         f"{str(err).splitlines()[1].strip()}") from None
    return model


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
    model = model_from_payload(payload, path)
    return LoadedCheckpoint(model.to(device).eval(), tokenizer_from_state(payload["tokenizer"]),
                            config_from_dict(payload["run_config"]), int(payload["progress"]["step"]))


def load_predictor(path: str | Path, device: str | torch.device = "cpu") -> SubgoalPredictor:
    """The evaluator's entry point: checkpoint (run dir, step dir or file) → SubgoalPredictor."""
    loaded = load_checkpoint(path, device)
    return SubgoalPredictor(loaded.model, loaded.tokenizer, device)
