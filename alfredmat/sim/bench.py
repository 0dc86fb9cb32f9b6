"""Speed of the symbolic evaluation: the expert replay of a whole split, timed end to end.

    alfredmat bench eval --alfred-root /data/alfred --split unseen --json
"""

from __future__ import annotations

import platform
import tempfile
import time
from typing import Any

from alfredmat.sim.evaluate import EvalConfig, run
from alfredmat.sim.metrics import headline


def bench_eval(alfred_root: str, split: str = "unseen", expert_nav: str = "expert") -> dict[str, Any]:
    """Replay every episode of `split` with the expert into a scratch directory; seconds and rates."""
    with tempfile.TemporaryDirectory(prefix="alfredmat-bench-") as out:
        t0 = time.perf_counter()
        res = run(EvalConfig(alfred_root=alfred_root, split=split, out=out, expert_nav=expert_nav))
        seconds = time.perf_counter() - t0
    h = headline(res)
    return {"benchmark": "eval", "split": split, "policy": "expert", "expert_nav": expert_nav,
            "episodes": h["episodes"], "seconds": round(seconds, 3),
            "episodes_per_s": round(h["episodes"] / seconds, 1) if seconds else None,
            "SR": h["SR"], "GC": h["GC"], "PLW_SR": h["PLW_SR"], "PLW_GC": h["PLW_GC"],
            "machine": platform.machine(), "python": platform.python_version()}
