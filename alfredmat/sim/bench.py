"""Speed of the symbolic evaluation: a whole split, replayed by the expert or acted by a trained model.

    alfredmat bench eval --alfred-root /data/alfred --split unseen --json
    alfredmat bench eval --alfred-root /data/alfred --split unseen --run runs/mat --json
"""

from __future__ import annotations

import platform
import tempfile
import time
from typing import Any

from alfredmat.sim.evaluate import EvalConfig, run
from alfredmat.sim.metrics import headline


def bench_eval(alfred_root: str, split: str = "unseen", expert_nav: str = "expert",
               run_dir: str | None = None) -> dict[str, Any]:
    """Evaluate every episode of `split` into a scratch directory (the expert, or the model of
    `run_dir`, closed loop plus the teacher-forced F1); seconds and rates, model loading included."""
    policy = "model" if run_dir else "expert"
    with tempfile.TemporaryDirectory(prefix="alfredmat-bench-") as out:
        t0 = time.perf_counter()
        res = run(EvalConfig(alfred_root=alfred_root, split=split, out=out, expert_nav=expert_nav, policy=policy,
                             run=run_dir))
        seconds = time.perf_counter() - t0
    h = headline(res)
    return {"benchmark": "eval", "split": split, "policy": policy, "run": run_dir, "expert_nav": expert_nav,
            "episodes": h["episodes"], "seconds": round(seconds, 3),
            "episodes_per_s": round(h["episodes"] / seconds, 1) if seconds else None,
            "SR": h["SR"], "GC": h["GC"], "PLW_SR": h["PLW_SR"], "PLW_GC": h["PLW_GC"],
            "machine": platform.machine(), "python": platform.python_version()}
