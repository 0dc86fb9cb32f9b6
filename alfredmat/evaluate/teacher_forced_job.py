"""The teacher-forced figures of one evaluation (f1.json and results.json's `per_subgoal_f1`, `teacher_forced`):
computed once per checkpoint, shards and episode limit, and reused by every evaluation that shares them.

They read the shards' own instructions, maps and ground-truth history, so no perception or language profile
and no closed-loop setting changes them; the ten language and perception evaluations of a cell and fold used
to compute the same numbers again (a quarter of a regime language evaluation's time at one thread). f1.json
records what they are a function of (`source`: the checkpoint file's SHA-1, the shard directory and its
manifest's SHA-1, the limit, the device); an f1.json with the same source, in this evaluation's directory or
another of the same run and fold, is copied instead of recomputed. One written before `source` existed is
never reused.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.inputs import shards_for
from alfredmat.evaluate.records import F1_FILE, RunDir
from alfredmat.util.errors import UnreadableFileError
from alfredmat.util.log import get_logger

log = get_logger(__name__)


def file_sha1(path: Path) -> str:
    """SHA-1 of a file's bytes (read in 8 MiB blocks)."""
    h = hashlib.sha1()
    with open(path, "rb") as f:
        while block := f.read(1 << 23):
            h.update(block)
    return h.hexdigest()


def figures_source(cfg: EvalConfig) -> dict[str, Any] | None:
    """What the teacher-forced figures of `cfg` are a function of (hashed once per evaluation); None when
    there are no shards of the fold to score."""
    from alfredmat.train.checkpoint import resolve_checkpoint

    shards = shards_for(cfg)
    if shards is None:
        return None
    checkpoint = resolve_checkpoint(cfg.checkpoint or cfg.run)
    manifest = shards / "manifest.json"
    return {"checkpoint_sha1": file_sha1(checkpoint), "shards": str(shards),
            "shards_manifest_sha1": file_sha1(manifest) if manifest.is_file() else None,
            "limit_episodes": cfg.limit or None, "device": cfg.device}


def results_entries(f1: dict[str, Any]) -> dict[str, Any]:
    """results.json's teacher-forced entries from an f1.json."""
    keys = ("type_accuracy", "argument_accuracy", "mask_instance_accuracy", "steps", "episodes")
    return {"per_subgoal_f1": {t: s["f1"] for t, s in f1["per_type"].items()},
            "teacher_forced": {k: f1[k] for k in keys}}


def reusable_figures(cfg: EvalConfig, out: Path, source: dict[str, Any] | None) -> dict[str, Any] | None:
    """results.json's teacher-forced entries from an f1.json with this evaluation's `source` (copied into
    `out` when it is another evaluation's); None when there is none, or no shards to score."""
    if source is None:
        return None
    candidates = [out / F1_FILE]
    if cfg.run:
        candidates += sorted(Path(cfg.run).glob(f"eval*/{out.name}/{F1_FILE}"))
    for path in candidates:
        try:
            f1 = RunDir(path.parent).f1()
        except UnreadableFileError:  # another evaluation's damaged file: not ours to judge here
            continue
        if f1 is not None and f1.get("source") == source:
            if path.parent.resolve() != out.resolve():
                RunDir.write_json(out / F1_FILE, f1)
                log.info(f"alfredmat: teacher-forced figures reused from {path}")
            return results_entries(f1)
    return None


def compute_figures(cfg: EvalConfig, out: Path, predictor_of: Callable[[str, str], Any],
                    source: dict[str, Any] | None) -> dict[str, Any]:
    """Per-subgoal F1 (results.json contract) and the full teacher-forced figures, written to f1.json with
    their `source` (`figures_source`); `predictor_of(checkpoint, device)` gives the model (the evaluation's
    own, loaded once per process)."""
    from alfredmat.evaluate.teacher_forced import teacher_forced

    if source is None:
        log.warning(f"alfredmat: no {cfg.split} shards found (pass --shards); per_subgoal_f1 left empty")
        return {"per_subgoal_f1": None}
    tf = teacher_forced(predictor_of(cfg.checkpoint or cfg.run, cfg.device), source["shards"],
                        limit_episodes=cfg.limit or None, show_progress=False)
    f1 = {"shards": source["shards"], **tf.to_dict(), "source": source}
    RunDir.write_json(out / F1_FILE, f1)
    return results_entries(f1)
