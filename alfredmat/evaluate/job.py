"""Closed-loop evaluation in the symbolic world: episodes.jsonl, results.json and final states.

    alfredmat eval --policy expert --split unseen --alfred-root /data/alfred --out runs/eval-expert

Episodes are appended to episodes.jsonl as they finish (flushed; a line torn by a crash is redone), so a
rerun with the same configuration skips what is done. One evaluation writes a directory at a time (its
lock), and each episode counts once. Unreadable trajectories get one stderr line and an `error` record.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from functools import lru_cache, partial
from pathlib import Path
from typing import Any

from alfredmat.alfred.detector import NoisyDetector, episode_seed
from alfredmat.alfred.inventory import Inventory
from alfredmat.alfred.language_profiles import load_language_profile, read_instruction
from alfredmat.alfred.layout import load_layout
from alfredmat.alfred.perception import PerceptionProfile
from alfredmat.alfred.splits import AlfredRoot, Episode
from alfredmat.alfred.trajectory import Trajectory, TrajectoryError, read_trajectory
from alfredmat.evaluate import parallel
from alfredmat.evaluate.config import EvalConfig
from alfredmat.evaluate.inputs import resolve_inputs, run_config
from alfredmat.evaluate.language import language_summary
from alfredmat.evaluate.metrics import results
from alfredmat.evaluate.records import RESULTS_FILE, RunDir
from alfredmat.evaluate.teacher_forced_job import compute_figures, figures_source, reusable_figures
from alfredmat.sim.episode import Runner
from alfredmat.sim.expert import ExpertPolicy
from alfredmat.sim.export import metadata, state_record
from alfredmat.sim.goals import Targets, WrapperSets, goal_conditions
from alfredmat.sim.loop import run_episode
from alfredmat.sim.policy import EpisodeContext, Policy
from alfredmat.sim.setup import episode_world
from alfredmat.sim.state import World
from alfredmat.util.io import atomic_write_text
from alfredmat.util.lock import run_lock
from alfredmat.util.log import get_logger
from alfredmat.util.memory import keep_freed_memory

log = get_logger(__name__)

def make_policy(cfg: EvalConfig, traj: Trajectory, world: World) -> Policy:
    """The configured policy (a model is loaded once per process). Only the expert is given the plan."""
    if cfg.policy == "model":
        from alfredmat.evaluate.model_policy import ModelPolicy

        return ModelPolicy(cached_predictor(cfg.checkpoint or cfg.run, cfg.device), cfg.sample, cfg.seed)
    return ExpertPolicy(traj, nav=cfg.expert_nav, objects=world.objects)


@lru_cache(maxsize=2)
def cached_predictor(path: str, device: str):
    """A run's predictor, loaded once per (checkpoint, device); torch is imported only here (also the subgoal mode's)."""
    from alfredmat.train.checkpoint import load_predictor

    return load_predictor(path, device)


@lru_cache(maxsize=16)
def cached_trajectory(path: str) -> Trajectory:
    """A traj_data.json read once per process: episodes of one trial share it (also the subgoal mode's)."""
    return read_trajectory(path)


def episode_inputs(ar: AlfredRoot, ep: Episode, inventory: Inventory | None) -> tuple[Trajectory, Any, tuple]:
    """An episode's trajectory (TrajectoryError when it cannot be evaluated), scene layout and static
    objects: what both evaluation modes build an episode's world from."""
    traj = cached_trajectory(str(ar.traj_path(ep.split, ep.task)))
    if not traj.has_plan or traj.pddl is None:
        raise TrajectoryError("no plan to evaluate")
    if not 0 <= ep.repeat_idx < len(traj.annotations):
        raise TrajectoryError(f"repeat_idx {ep.repeat_idx} outside {len(traj.annotations)} annotations")
    layout = load_layout(str(ar.layouts), traj.scene_num)
    static = inventory.static_ids(traj.scene_num) if inventory is not None else ()
    return traj, layout, static


def evaluate_episode(ar: AlfredRoot, ep: Episode, cfg: EvalConfig, states_dir: Path | None,
                     inventory: Inventory | None = None, observations_dir: Path | None = None,
                     recorder: Any = None) -> dict[str, Any]:
    """Run one episode; returns its episodes.jsonl record (TrajectoryError for an unusable file).

    `recorder` (alfredmat.sim.recording.Recorder) watches the episode for `alfredmat viz`: it wraps the
    policy and observes the runner's steps without acting, so the record is the same with it."""
    traj, layout, static = episode_inputs(ar, ep, inventory)
    expert_path = cfg.policy == "expert" and cfg.expert_nav in ("expert", "replay")
    world = episode_world(traj, layout, static, expert_path=expert_path)
    policy = make_policy(cfg, traj, world)
    detector = NoisyDetector(cfg.noisy, episode_seed(cfg.perception_seed, traj.task_id, ep.repeat_idx)) \
        if cfg.noisy is not None and policy.observes else None
    runner = Runner(world, layout.grid, cfg.limits, observe=policy.observes, perception=detector)
    read = read_instruction(cfg.language_profile or load_language_profile("original"),
                            [a.task_desc for a in traj.annotations], ep.repeat_idx, traj.task_id, cfg.language_seed)
    goal = read.text  # what the policy reads; the world and the goal conditions are the trial's
    if recorder is not None:
        policy = recorder.attach(runner, policy, traj, goal)
    maps: list[str] = []
    dump = (lambda k, snap: maps.append(json.dumps(snap.to_json(k)))) if observations_dir is not None else None
    outcomes = run_episode(runner, policy, EpisodeContext(traj.task_id, ep.repeat_idx, goal), on_subgoal=dump)
    if observations_dir is not None:
        atomic_write_text(observations_dir / f"{traj.task_id}_{ep.repeat_idx}.jsonl", "".join(m + "\n" for m in maps))
    meta = metadata(world)
    sets = WrapperSets(frozenset(world.heated), frozenset(world.cooled), frozenset(world.cleaned))
    s, ts = goal_conditions(traj.task_type, Targets.from_pddl(traj.pddl), meta, sets)
    if states_dir is not None:
        header = {"task_id": traj.task_id, "repeat_idx": ep.repeat_idx, "task_type": traj.task_type,
                  "pddl_params": asdict(traj.pddl)}
        RunDir.write_json(states_dir / f"{traj.task_id}_{ep.repeat_idx}.json", state_record(world, meta, header, s, ts))
    rec = {"task": ep.task, "trial": traj.task_id, "type": traj.task_type, "repeat_idx": ep.repeat_idx,
           "goal_instr": goal, "completed_goal_conditions": s, "total_goal_conditions": ts, "success": s == ts,
           "path_len": runner.steps, "expert_len": len(traj.low), "failures": runner.failures,
           "end_reason": runner.end_reason, "subgoals": len(outcomes),
           "failed_subgoals": [f"{o.subgoal.action} {o.object_id}: {o.reason}" for o in outcomes if not o.success]}
    if detector is not None:
        rec["perception"] = detector.record()
    if cfg.reworded is not None:
        rec["language"] = read.record(cfg.reworded)
    if recorder is not None:
        recorder.finish(outcomes, rec)
    return rec


def episode_record(ar: AlfredRoot, ep: Episode, cfg: EvalConfig, states: Path | None, inventory: Inventory | None,
                   observations: Path | None) -> dict[str, Any]:
    """evaluate_episode's record, or an `error` record (with one stderr line) for an unusable trajectory."""
    try:
        return evaluate_episode(ar, ep, cfg, states, inventory, observations)
    except TrajectoryError as e:
        log.warning(f"{ar.traj_path(ep.split, ep.task)}: {e}")
        return {"task": ep.task, "repeat_idx": ep.repeat_idx, "error": str(e)}


def run(cfg: EvalConfig, progress: Callable[[int, int], Any] | None = None, workers: int = 1) -> dict[str, Any]:
    """Evaluate the split (resuming), write results.json, return it; one evaluation per --out at a time.
    `workers` > 1 shares the episodes out over that many processes (evaluate/parallel.py: the same records,
    in the same order)."""
    keep_freed_memory()
    with run_lock(Path(cfg.out), "an evaluation"):
        return _run(cfg, progress, workers)


def _run(cfg: EvalConfig, progress: Callable[[int, int], Any] | None, workers: int) -> dict[str, Any]:
    ar = AlfredRoot.find(cfg.alfred_root)
    if cfg.policy == "model":  # a missing or broken checkpoint fails before anything is written or built
        cached_predictor(cfg.checkpoint or cfg.run, cfg.device)
    episodes = select_episodes(ar.episodes(cfg.split), cfg.every, cfg.limit)
    inputs = resolve_inputs(cfg, ar, episodes)  # a mismatch or a damaged run config: nothing written yet
    rundir = RunDir(Path(cfg.out))
    rundir.record(cfg.identity(), asdict(cfg))
    done = rundir.finished()
    todo = [e for e in episodes if (e.task, e.repeat_idx) not in done]
    states = rundir.path / "states" if cfg.dump_states else None
    observations = rundir.path / "observations" if cfg.dump_observations else None
    if observations is not None:
        observations.mkdir(parents=True, exist_ok=True)
    inventory = inputs.inventory
    evaluate = partial(episode_record, ar, cfg=cfg, states=states, inventory=inventory, observations=observations)
    # the teacher-forced figures: another evaluation's of the same checkpoint and shards, else computed in a
    # worker beside the episodes (with one process: at the end)
    source = figures_source(cfg) if cfg.policy == "model" else None
    reused = reusable_figures(cfg, rundir.path, source)
    with parallel.Workers(workers) as pool, rundir.appender() as append:
        side = (pool.submit(partial(compute_figures, cfg, rundir.path, cached_predictor, source), evaluate)
                if cfg.policy == "model" and reused is None else None)
        for i, rec in enumerate(pool.map(evaluate, todo)):
            append(rec)
            if progress is not None:
                progress(len(episodes) - len(todo) + i + 1, len(episodes))
        side_result = reused if reused is not None else side.get() if side is not None else {}
    wanted = {(e.task, e.repeat_idx) for e in episodes}
    recs = [r for r in rundir.records() if (r["task"], r["repeat_idx"]) in wanted]
    res = results(recs, {**asdict(cfg), "inventory_digest": inventory.digest(),
                         "training_perception": training_perception(cfg),
                         "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")})
    res["inputs"] = inputs.record  # which shards and inventory, checked against the root
    if cfg.noisy is not None:
        res["perception"] = perception_summary(cfg.noisy, recs)
    if cfg.reworded is not None:
        res["language"] = language_summary(cfg.reworded, recs)
    res.update(side_result)
    RunDir.write_json(rundir.path / RESULTS_FILE, res)
    return res


def perception_summary(profile: PerceptionProfile, recs: list[dict[str, Any]]) -> dict[str, Any]:
    """results.json's `perception`: the profile, its parameters, and what its noise did over the episodes."""
    per = [r["perception"] for r in recs if "perception" in r]
    keys = ("observations", "in_view", "missed", "confused", "spurious", "bleed_voxels", "forgotten")
    totals: dict[str, Any] = {k: int(sum(p[k] for p in per)) for k in keys}
    detected = totals["in_view"] - totals["missed"]
    totals["missed_fraction"] = round(totals["missed"] / totals["in_view"], 4) if totals["in_view"] else 0.0
    totals["confused_fraction"] = round(totals["confused"] / detected, 4) if detected else 0.0
    totals["spurious_per_episode"] = round(totals["spurious"] / len(per), 3) if per else 0.0
    totals["depth_shift_m_mean"] = round(
        sum(p["depth_shift_m"] * (p["in_view"] - p["missed"]) for p in per) / detected, 4) if detected else 0.0
    return {"profile": profile.name, "params": profile.params(), "episodes": len(per), "totals": totals}


def training_perception(cfg: EvalConfig) -> dict[str, Any] | None:
    """The perception the run's training shards were made with (their manifest), recorded beside the
    evaluation's own: training on noisy maps and testing on the oracle's is a legitimate experiment."""
    if cfg.policy != "model":
        return None
    from alfredmat.preprocess.manifest import MANIFEST_FILE, Manifest

    train_dir = run_config(cfg).get("data", {}).get("shards", "")
    if not train_dir or not (Path(train_dir) / MANIFEST_FILE).is_file():
        return None
    return Manifest.read(train_dir).perception or {"profile": "oracle"}


def select_episodes(episodes: list, every: int = 1, limit: int | None = None) -> list:
    """Every `every`-th episode, then the first `limit` of those."""
    chosen = episodes[::every]
    return chosen[:limit] if limit is not None else chosen
