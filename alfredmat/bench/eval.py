"""Speed of the symbolic evaluation: a whole split, replayed by the expert or acted by a trained model.

    alfredmat bench eval --alfred-root /data/alfred --split unseen --json
    alfredmat bench eval --alfred-root /data/alfred --split unseen --run runs/mat --json
    alfredmat bench eval --alfred-root /data/alfred --run runs/mat --perception oracle,high --every 3 --json
"""

from __future__ import annotations

import platform
import tempfile
import time
from typing import Any

from alfredmat.bench.config import BenchEvalConfig
from alfredmat.evaluate.job import EvalConfig, run
from alfredmat.evaluate.metrics import headline
from alfredmat.util.provenance import cpu


def bench_eval(alfred_root: str, split: str = "unseen", expert_nav: str = "expert",
               run_dir: str | None = None, perception: tuple[str, ...] = ("oracle",), every: int = 1,
               checkpoint: str | None = None, workers: int = 1) -> dict[str, Any]:
    """Evaluate every (`every`-th) episode of `split` into a scratch directory (the expert, or the model of
    `run_dir`, closed loop plus the teacher-forced F1); seconds and rates, model loading included. With
    several perception profiles, each is timed in turn in this process, and each one's time is also given
    as a ratio to the first's (`seconds_ratio`); the top level is the first profile's. `workers` > 1 shares
    the episodes out over that many processes (evaluate/parallel.py), their start-up included in the time."""
    policy = "model" if run_dir or checkpoint else "expert"
    out: dict[str, Any] = {}
    for prof in perception:
        with tempfile.TemporaryDirectory(prefix="alfredmat-bench-") as tmp:
            t0 = time.perf_counter()
            res = run(EvalConfig(alfred_root=alfred_root, split=split, out=tmp, expert_nav=expert_nav, policy=policy,
                                 run=run_dir, checkpoint=checkpoint, every=every, perception=prof), workers=workers)
            seconds = time.perf_counter() - t0
        h = headline(res)
        out[prof] = {"perception": prof, "episodes": h["episodes"], "seconds": round(seconds, 3),
                     "episodes_per_s": round(h["episodes"] / seconds, 1) if seconds else None,
                     "SR": h["SR"], "GC": h["GC"], "PLW_SR": h["PLW_SR"], "PLW_GC": h["PLW_GC"]}
    first = out[perception[0]]
    for r in out.values():
        r["seconds_ratio"] = round(r["seconds"] / first["seconds"], 3) if first["seconds"] else None
    import torch

    return {"benchmark": "eval", "split": split, "policy": policy, "run": run_dir, "checkpoint": checkpoint,
            "expert_nav": expert_nav, "every": every, "workers": workers, "threads": torch.get_num_threads(),
            **first,
            **({"profiles": out} if len(out) > 1 else {}),
            "machine": platform.machine(), "cpu": cpu(), "python": platform.python_version()}


def run_bench(cfg: BenchEvalConfig) -> dict[str, Any]:
    """`alfredmat bench eval`: the task mode per perception profile (`bench_eval`), or with `cfg.subgoals`
    the subgoal mode against the task mode (evaluate/subgoals.py, `bench_subgoal_mode`: its result has
    `subgoal_evaluations`)."""
    from alfredmat.evaluate.parallel import default_workers

    if cfg.subgoals is not None:
        from alfredmat.evaluate.subgoals import bench_subgoal_mode
        from alfredmat.sim.subgoal_eval import parse_subgoals

        return bench_subgoal_mode(cfg.alfred_root, cfg.split, cfg.every, None, cfg.run, cfg.checkpoint,
                                  parse_subgoals(cfg.subgoals))
    return bench_eval(cfg.alfred_root, cfg.split, run_dir=cfg.run, perception=cfg.perception, every=cfg.every,
                      checkpoint=cfg.checkpoint, workers=cfg.workers or default_workers())
