"""`alfredmat preprocess`'s settings, `PreprocessConfig`, checked when built; torch-free (the command line
generates its options from the fields, alfredmat/cli_options.py)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from alfredmat.util.options import CONFIG_ONLY

if TYPE_CHECKING:  # the domain loads with the first config built, not with the command line's --help
    from alfredmat.alfred.perception import PerceptionProfile


@dataclass(frozen=True)
class PreprocessConfig:
    """What `alfredmat preprocess` writes, and how.

    Attributes:
        alfred_root: ALFRED checkout (data/json_2.1.0, data/splits, gen/layouts).
        out: output directory; one sub-directory of shards per split.
        splits: the splits to preprocess.
        workers: worker processes.
        strict: exit 1 if any trajectory is rejected.
        chunk_size: trajectories per shard file.
        show_progress: show a progress bar (library callers such as the benchmark turn it off).
        inventory: static-object inventory file (default: built from the root's train + valid plans once,
            cached; copied to OUT).
        perception: perception profile of the states (maps): oracle | low | medium | high | FILE.toml
            (alfred/perception.py); the targets stay the expert's; recorded in the manifest.
        perception_seed: seed of the maps' perception noise (per trajectory).
    """

    alfred_root: str
    out: str
    splits: tuple[str, ...] = ("train", "valid_seen", "valid_unseen")
    workers: int = field(default_factory=lambda: max(1, os.cpu_count() or 1))
    strict: bool = False
    chunk_size: int = 256
    show_progress: bool = field(default=True, metadata=CONFIG_ONLY)
    inventory: str | None = None
    perception: str = "oracle"
    perception_seed: int = 0

    def __post_init__(self) -> None:
        from alfredmat.alfred.perception import load_profile
        from alfredmat.alfred.splits import SPLIT_ALIASES, SPLITS

        object.__setattr__(self, "profile", load_profile(self.perception))
        object.__setattr__(self, "splits", tuple(SPLIT_ALIASES.get(s, s) for s in self.splits))
        bad = [s for s in self.splits if s not in SPLITS]
        if bad:
            raise ValueError(f"splits: unknown split {bad[0]!r} (choose from {', '.join(SPLITS)})")
        if self.workers < 1:
            raise ValueError(f"workers: must be at least 1, got {self.workers}")
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size: must be at least 1, got {self.chunk_size}")

    @property
    def noisy(self) -> PerceptionProfile | None:
        """The maps' perception profile when it is not the oracle."""
        return None if self.profile.is_oracle else self.profile

    def perception_record(self) -> dict | None:
        """What the manifest and chunk records say of the maps' perception (None: the oracle, recorded
        nowhere, so that oracle shards are those of shard format 2.0 byte for byte)."""
        p = self.noisy
        if p is None:
            return None
        return {"profile": p.name, "params": p.params(), "seed": self.perception_seed,
                "noise_episode": "repeat_idx 0 (one map sequence per trajectory)"}
