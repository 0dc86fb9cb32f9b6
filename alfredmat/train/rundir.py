"""The training run directory: config.toml with its provenance record (written before training
starts), starts.jsonl (one line per invocation: fresh or resumed, from which step), metrics.jsonl (one
object per step), and the `--lm tiny` tokenizer and LM config under lm/."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import torch

from alfredmat.train.config import TrainConfig
from alfredmat.train.dist import Dist
from alfredmat.util.io import atomic_write_text
from alfredmat.util.jsonl import read_jsonl
from alfredmat.util.provenance import record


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
    atomic_write_text(out / "config.toml", tomli_w.dumps({**cfg.to_dict(), "record": record()}))


STARTS_FILE = "starts.jsonl"


def record_start(run_dir: Path, step: int) -> str | None:
    """starts.jsonl: one line per invocation of the run (the step it started from, 0 for a fresh run, and the
    provenance), so that whether and where a run was resumed can be read from its files. Returns a warning
    when the run resumes on a CPU other than the one of its last start: from there it rounds differently, so
    it is no longer the run an uninterrupted training would have made (docs/training.md)."""
    path = run_dir / STARTS_FILE
    earlier = read_jsonl(path) if path.is_file() else []
    line = {"step": step, "at": time.strftime("%Y-%m-%dT%H:%M:%S"), **record(run_dir)}
    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in [*earlier, line]))
    before = earlier[-1].get("cpu") if earlier else None
    if before is not None and before != line["cpu"]:
        return (f"{path}: resumed at step {step} on another CPU ({line['cpu']}; the last start had {before}): "
                f"the steps from here round differently, so this is not the run an uninterrupted training makes")
    return None


def save_tiny_lm(lm: torch.nn.Module, tokenizer: Any, run_dir: Path) -> None:
    """Keep the `--lm tiny` tokenizer and LM config with the run (they are in every checkpoint too)."""
    (run_dir / "lm").mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "lm" / "tokenizer.json", tokenizer.backend_tokenizer.to_str())
    atomic_write_text(run_dir / "lm" / "config.json", lm.config.to_json_string())


class MetricsLog:
    """metrics.jsonl on rank 0: one object per step; on resume, lines past the checkpoint are dropped."""

    def __init__(self, run_dir: Path, d: Dist, resume_step: int | None) -> None:
        self.path = run_dir / "metrics.jsonl"
        self.enabled = d.main
        if self.enabled and resume_step is not None and self.path.exists():
            kept = [r for r in read_jsonl(self.path) if r.get("step", 0) <= resume_step]  # a torn line is dropped
            atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in kept))

    def write(self, record: dict) -> None:
        """Append one record (flushed, so a crash loses at most the current line)."""
        if self.enabled:
            with self.path.open("a") as f:
                f.write(json.dumps(record) + "\n")
