"""`alfredmat viz`'s settings, `VizConfig`; light (no numpy, no cv2: alfredmat/viz.py draws), so that the
command line generates its options from the fields."""

from __future__ import annotations

from dataclasses import dataclass, field

from alfredmat.evaluate.config import Device, Policy
from alfredmat.sim.nav import ExpertNav
from alfredmat.util.options import flag

FPS = 4  # frames per second of the video: one frame per counted low-level step


@dataclass(frozen=True)
class VizConfig:
    """One `alfredmat viz` call: which evaluation setting, which episode, where to write.

    Attributes:
        out: directory for <task_id>_<repeat_idx>.mp4 and .png.
        episode: TASK_ID[:REPEAT]: trial id (or task folder/trial id); REPEAT 0 unless given.
        index: the split's N-th episode (oct21.json order) instead.
        split: seen | unseen | train (default unseen, or the --eval's split).
        alfred_root: ALFRED checkout (default: the --eval's).
        policy: model: a trained run | expert: the demonstration.
        run: training run directory (policy model).
        checkpoint: checkpoint file or step directory (default: the run's last).
        eval_dir: an `alfredmat eval` output directory: its config.toml says policy, run, checkpoint,
            sample, seed; its episodes.jsonl is checked against.
        expert_nav: the expert's navigation (see eval --help).
        sample: sample as `eval --sample` does (seeded).
        seed: sampling seed.
        device: where the model runs.
        fps: video frame rate; one frame per low-level step.
    """

    out: str
    episode: str | None = None
    index: int | None = field(default=None, metadata=flag(min=0))
    split: str | None = None
    alfred_root: str | None = None
    policy: Policy = "model"
    run: str | None = None
    checkpoint: str | None = None
    eval_dir: str | None = field(default=None, metadata=flag(decls=("--eval",)))
    expert_nav: ExpertNav = "expert"
    sample: bool = False
    seed: int = 0
    device: Device = "cpu"
    fps: int = field(default=FPS, metadata=flag(min=1))
