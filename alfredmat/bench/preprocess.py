"""`alfredmat bench preprocess`: trajectories/s and output size of preprocessing, measured in one run.

    alfredmat bench preprocess --alfred-root ~/alfred --splits train,valid_seen,valid_unseen --json
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from alfredmat.preprocess.run import PreprocessConfig, run


@dataclass
class PreprocessBench:
    """One timed preprocessing run into a fresh temporary directory."""

    splits: list[str]
    workers: int
    trajectories: int
    subgoals: int
    rejected: int
    seconds: float
    trajectories_per_s: float
    output_mb: float


def bench(alfred_root: str, splits: tuple[str, ...], workers: int) -> PreprocessBench:
    """Preprocess the splits from scratch and measure wall time and bytes written."""
    with tempfile.TemporaryDirectory(prefix="alfredmat-bench-") as tmp:
        cfg = PreprocessConfig(alfred_root, tmp, splits, workers=workers, show_progress=False)
        t0 = time.perf_counter()
        reports = run(cfg)
        seconds = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    n = sum(r.counts["trajectories"] for r in reports)
    return PreprocessBench(list(cfg.splits), workers, n, sum(r.counts["subgoals"] for r in reports),
                           sum(len(r.rejected) for r in reports), round(seconds, 2),
                           round(n / seconds, 1), round(size / 2**20, 2))
