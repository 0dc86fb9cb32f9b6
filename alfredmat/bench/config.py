"""The benchmarks' settings, one dataclass per `alfredmat bench` command; torch-free, so that the command
line generates their options from the fields (alfredmat/cli_options.py) without loading the jobs."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from alfredmat.util.options import CONFIG_ONLY, flag

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ALFRED_SRC = REPO.parent / "shared" / "alfred"  # as tests/conftest.py: ../shared/alfred
GPU_SUMMARY = "docs/results/gpu/summary.json"
GPU_PLAN = "runs/gpu-check-plan.json"


@dataclass(frozen=True)
class BenchPreprocessConfig:
    """`alfredmat bench preprocess`: preprocessing from scratch, timed.

    Attributes:
        alfred_root: ALFRED checkout.
        splits: the splits to preprocess.
        workers: worker processes.
    """

    alfred_root: str
    splits: tuple[str, ...] = ("train", "valid_seen", "valid_unseen")
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)


@dataclass(frozen=True)
class BenchTrainConfig:
    """`alfredmat bench train`: one training step, timed (the command line sets the rounds and threads).

    Attributes:
        steps: subgoal steps in the episode.
        tokens: instruction length in tokens (the model pads to 50).
        repeats: timed rounds of the clean and fused steps (medians reported; one untimed warm-up each).
        naive_repeats: timed repetitions of the (slow) naive step.
        alpha: adversarial steps.
        threads: torch CPU threads (0 = torch's default).
        seed: seed of the random weights and inputs.
        cpu_episodes: episodes of the CPU configuration's batch.
        cpu_steps: subgoal steps per episode of the CPU configuration: ALFRED train averages 7.3 (the first
            630 trajectories).
        cpu_tokens: task_desc tokens of the CPU configuration, with [CLS]/[SEP].
    """

    steps: int = field(default=10, metadata=CONFIG_ONLY)
    tokens: int = field(default=50, metadata=CONFIG_ONLY)
    repeats: int = field(default=5, metadata=flag(min=1))
    naive_repeats: int = field(default=2, metadata=flag(min=1))
    alpha: int = field(default=7, metadata=CONFIG_ONLY)
    threads: int = field(default=0, metadata=flag(min=0))
    seed: int = field(default=0, metadata=CONFIG_ONLY)
    cpu_episodes: int = field(default=4, metadata=CONFIG_ONLY)
    cpu_steps: int = field(default=7, metadata=CONFIG_ONLY)
    cpu_tokens: int = field(default=16, metadata=CONFIG_ONLY)


@dataclass(frozen=True)
class BenchEvalConfig:
    """`alfredmat bench eval`: the evaluation of a whole split, timed.

    Attributes:
        alfred_root: ALFRED checkout.
        split: seen | unseen | train.
        run: a training run: time the model policy instead of the expert.
        checkpoint: the run's checkpoint to time (default: its last).
        perception: perception profiles, timed one after the other (e.g. oracle,high: the ratio to the
            first is printed).
        every: every K-th episode of the split only.
        subgoals: time ALFRED's subgoal mode (all | TYPE,TYPE) against the task mode on the same episodes:
            seconds per episode and the ratio.
        workers: worker processes (0 = one per core; 1 = the sequential loop).
    """

    alfred_root: str
    split: str = "unseen"
    run: str | None = None
    checkpoint: str | None = None
    perception: tuple[str, ...] = ("oracle",)
    every: int = field(default=1, metadata=flag(min=1))
    subgoals: str | None = None
    workers: int = field(default=0, metadata=flag(min=0))


@dataclass(frozen=True)
class GpuCheckConfig:
    """`alfredmat bench gpu`: where the check works, reads the ALFRED data from, writes its summary.

    Attributes:
        out: JSON summary (default docs/results/gpu/summary.json; with --dry-run runs/gpu-check-plan.json).
        work: working directory for data, runs, logs; must be new or empty.
        alfred_src: directory with unpack.py and the ALFRED archives (default ../shared/alfred of the
            checkout).
        dry_run: plan and validate every step; nothing runs on CUDA.
        workers: preprocessing worker processes.
    """

    out: str | None = None
    work: str = "runs/gpu-check"
    alfred_src: str | None = None
    dry_run: bool = field(default=False, metadata=flag(decls=("--dry-run",)))
    workers: int = field(default=8, metadata=flag(min=1))

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", self.out or (GPU_PLAN if self.dry_run else GPU_SUMMARY))
        object.__setattr__(self, "alfred_src", self.alfred_src or str(DEFAULT_ALFRED_SRC))
