"""`alfredmat eval --subgoals`: ALFRED's subgoal evaluation over a split, resumable, in ALFRED's layout.

    alfredmat eval --policy expert --subgoals all --split unseen --alfred-root /data/alfred --out runs/sg-expert
    alfredmat eval --run runs/mat --subgoals PickupObject,PutObject --split seen --alfred-root /data/alfred

One episodes.jsonl line per episode (all its evaluated subgoals), flushed; a rerun with the same settings
skips finished episodes. subgoal_results.json is ALFRED's file: `successes` and `failures` per subgoal type
(its log entries), `results` per type with `sr`, `successes`, `evals`, `sr_plw`, and `all` pooled.
With `--run` and no `--out` it lives in the run's eval/<split>/subgoals/, beside the task mode's results.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from alfredmat.alfred.detector import NoisyDetector, episode_seed
from alfredmat.alfred.inventory import Inventory, inventory_for
from alfredmat.alfred.splits import AlfredRoot, Episode
from alfredmat.alfred.trajectory import TrajectoryError
from alfredmat.evaluate.config import SUBGOALS_SUBDIR
from alfredmat.evaluate.inputs import resolve_inputs, shards_inventory
from alfredmat.evaluate.job import (
    EvalConfig,
    cached_predictor,
    episode_inputs,
    make_policy,
    select_episodes,
)
from alfredmat.evaluate.records import RunDir
from alfredmat.sim.episode import Runner
from alfredmat.sim.policy import EpisodeContext
from alfredmat.sim.setup import episode_world
from alfredmat.sim.subgoal_eval import ALFRED_SUBGOALS, ScriptedPolicy, evaluable, evaluate_subgoals, unscorable
from alfredmat.util.lock import run_lock
from alfredmat.util.log import get_logger
from alfredmat.util.provenance import cpu

log = get_logger(__name__)

RESULTS_FILE = "subgoal_results.json"
SUBDIR = SUBGOALS_SUBDIR  # under a run's eval/<split>/


def identity(cfg: EvalConfig, subgoals: tuple[str, ...]) -> dict[str, Any]:
    """What a resumed subgoal run must share with the recorded one."""
    return {**cfg.identity(), "mode": "subgoals", "subgoals": list(subgoals)}


def evaluate_episode(ar: AlfredRoot, ep: Episode, cfg: EvalConfig, subgoals: tuple[str, ...],
                     inventory: Inventory | None = None) -> dict[str, Any]:
    """Every plan subgoal of a requested type of one episode; its episodes.jsonl record."""
    traj, layout, static = episode_inputs(ar, ep, inventory)
    # the replay walks the expert's route as the task mode's expert does; a model then steps on the floor plan only
    world = episode_world(traj, layout, static, expert_path=cfg.expert_nav in ("expert", "replay"))
    agent_cells = world.floor if cfg.policy == "model" else None
    model = make_policy(cfg, traj, world) if cfg.policy == "model" else None
    observes = model.observes if model is not None else True
    detector = NoisyDetector(cfg.noisy, episode_seed(cfg.perception_seed, traj.task_id, ep.repeat_idx)) \
        if cfg.noisy is not None and observes else None
    runner = Runner(world, layout.grid, cfg.limits, observe=observes, perception=detector)
    ann = traj.annotations[ep.repeat_idx]
    ks = evaluable(traj, subgoals)
    ctx = EpisodeContext(traj.task_id, ep.repeat_idx, ann.task_desc)

    def policy_for(rest):  # a model is the same for every k; the expert continues its own script
        return model if model is not None else ScriptedPolicy(rest)

    res = evaluate_subgoals(runner, traj, ks, cfg.expert_nav, policy_for, ctx, agent_cells)
    return {"task": ep.task, "trial": traj.task_id, "type": traj.task_type, "repeat_idx": ep.repeat_idx,
            "goal_instr": ann.task_desc,
            "subgoals": [{**asdict(r), "subgoal_instr": ann.high_descs[r.subgoal_idx]
                          if r.subgoal_idx < len(ann.high_descs) else ""} for r in res],
            "unscorable": [{"subgoal_idx": h.high_idx, "subgoal_type": h.action, "why": why} for h in traj.high
                           if h.action in subgoals and (why := unscorable(traj, h.high_idx))]}


def log_entry(rec: dict[str, Any], sg: dict[str, Any]) -> dict[str, Any]:
    """ALFRED's per-subgoal log entry (its key names; no `reward`: the world has no reward model)."""
    weight = sg["expert_len"]
    spl = float(sg["success"]) * min(1.0, weight / max(sg["path_len"], 1))
    return {"trial": rec["trial"], "type": rec["type"], "repeat_idx": rec["repeat_idx"],
            "subgoal_idx": sg["subgoal_idx"], "subgoal_type": sg["subgoal_type"], "subgoal_instr": sg["subgoal_instr"],
            "subgoal_success_spl": spl, "subgoal_path_weighted_success_spl": spl * weight,
            "subgoal_path_len_weight": float(weight),
            "path_len": sg["path_len"], "end_reason": sg["end_reason"], "held_at_handover": sg["held_at_handover"]}


def _figures(entries: list[dict[str, Any]], n_success: int) -> dict[str, Any]:
    """ALFRED's per-type figures: sr, successes, evals, sr_plw (zeros without evaluations, as ALFRED)."""
    n = len(entries)
    weight = sum(e["subgoal_path_len_weight"] for e in entries)
    plw = sum(e["subgoal_path_weighted_success_spl"] for e in entries)
    return {"sr": n_success / n if n else 0.0, "successes": n_success, "evals": n,
            "sr_plw": plw / weight if weight else 0.0}


def subgoal_results(records: Iterable[dict[str, Any]], subgoals: tuple[str, ...],
                    config: dict[str, Any]) -> dict[str, Any]:
    """The subgoal_results.json document."""
    records = list(records)
    succ: dict[str, list] = {t: [] for t in subgoals}
    fail: dict[str, list] = {t: [] for t in subgoals}
    for rec in records:
        for sg in rec.get("subgoals", []):
            if sg["subgoal_type"] in succ:
                (succ if sg["success"] else fail)[sg["subgoal_type"]].append(log_entry(rec, sg))
    results = {t: _figures(succ[t] + fail[t], len(succ[t])) for t in subgoals}
    every_s = [e for t in subgoals for e in succ[t]]
    results["all"] = _figures(every_s + [e for t in subgoals for e in fail[t]], len(every_s))
    skipped = [{"trial": r["trial"], "repeat_idx": r["repeat_idx"], **u} for r in records for u in r.get("unscorable", [])]
    return {"successes": succ, "failures": fail, "results": results, "unscorable": skipped,
            "errors": [{"task": r["task"], "repeat_idx": r["repeat_idx"], "error": r["error"]}
                       for r in records if r.get("error")],
            "config": config}


def run_subgoals(cfg: EvalConfig, subgoals: tuple[str, ...] = ALFRED_SUBGOALS,
                 progress: Callable[[int, int], Any] | None = None) -> dict[str, Any]:
    """Evaluate the split's subgoals (resuming), write subgoal_results.json, return it; one evaluation per
    --out at a time (the run-directory lock, as `eval`'s)."""
    with run_lock(Path(cfg.out), "a subgoal evaluation"):
        return _run_subgoals(cfg, subgoals, progress)


def _run_subgoals(cfg: EvalConfig, subgoals: tuple[str, ...], progress: Callable[[int, int], Any] | None) -> dict:
    ar = AlfredRoot.find(cfg.alfred_root)
    if cfg.policy == "model":
        cached_predictor(cfg.checkpoint or cfg.run, cfg.device)
    episodes = select_episodes(ar.episodes(cfg.split), cfg.every, cfg.limit)
    inputs = resolve_inputs(cfg, ar, episodes, with_shards=False)  # the inventory, checked against the root
    rundir = RunDir(Path(cfg.out))
    rundir.record(identity(cfg, subgoals), {**asdict(cfg), "subgoals": list(subgoals)})
    done = rundir.finished()
    todo = [e for e in episodes if (e.task, e.repeat_idx) not in done]
    inventory = inputs.inventory
    with rundir.appender() as append:
        for i, ep in enumerate(todo):
            try:
                rec = evaluate_episode(ar, ep, cfg, subgoals, inventory)
            except TrajectoryError as e:
                log.warning(f"{ar.traj_path(ep.split, ep.task)}: {e}")
                rec = {"task": ep.task, "repeat_idx": ep.repeat_idx, "error": str(e)}
            append(rec)
            if progress is not None:
                progress(len(episodes) - len(todo) + i + 1, len(episodes))
    wanted = {(e.task, e.repeat_idx) for e in episodes}
    recs = [r for r in rundir.records() if (r["task"], r["repeat_idx"]) in wanted]
    res = subgoal_results(recs, subgoals, {**asdict(cfg), "subgoals": list(subgoals), "mode": "subgoals",
                                           "inventory_digest": inventory.digest(),
                                           "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")})
    res["inputs"] = inputs.record
    RunDir.write_json(rundir.path / RESULTS_FILE, res)
    return res


def bench_subgoal_mode(alfred_root: str, split: str = "unseen", every: int = 1, limit: int | None = None,
                       run_dir: str | None = None, checkpoint: str | None = None,
                       subgoals: tuple[str, ...] = ALFRED_SUBGOALS) -> dict[str, Any]:
    """`bench eval --subgoals`: the subgoal mode's seconds per episode against the task mode's, on the same
    episodes in this process (episode loops only: no model loading, no teacher-forced F1, no files)."""
    from alfredmat.evaluate.job import evaluate_episode as task_episode

    policy = "model" if run_dir or checkpoint else "expert"
    cfg = EvalConfig(alfred_root=alfred_root, split=split, out="", policy=policy, run=run_dir, checkpoint=checkpoint)
    ar = AlfredRoot.find(alfred_root)
    if policy == "model":
        cached_predictor(cfg.checkpoint or cfg.run, cfg.device)
    inventory = inventory_for(ar.root, cfg.inventory or shards_inventory(cfg))
    episodes = select_episodes(ar.episodes(cfg.split), every, limit)
    for ep in episodes[:1]:  # warm-up: caches (trajectory, layout, planner) out of both timings
        task_episode(ar, ep, cfg, None, inventory)
    t0 = time.perf_counter()
    for ep in episodes:
        task_episode(ar, ep, cfg, None, inventory)
    task_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    evals = sum(len(evaluate_episode(ar, ep, cfg, subgoals, inventory)["subgoals"]) for ep in episodes)
    sub_s = time.perf_counter() - t0
    n = max(len(episodes), 1)
    return {"benchmark": "eval-subgoals", "split": cfg.split, "policy": policy, "run": run_dir, "every": every,
            "episodes": len(episodes), "subgoal_evaluations": evals,
            "task_s_per_episode": round(task_s / n, 4), "subgoal_s_per_episode": round(sub_s / n, 4),
            "subgoal_s_per_evaluation": round(sub_s / max(evals, 1), 4),
            "ratio": round(sub_s / task_s, 2) if task_s else None, "cpu": cpu()}
