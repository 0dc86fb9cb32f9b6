"""The subgoal loop: a policy's subgoals grounded, navigated to and executed in a `Runner`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from alfredmat.sim.episode import MapSnapshot, Runner
from alfredmat.sim.navigation import (
    exploration_waypoints,
    horizon_towards,
    look_actions,
    nearest_goal,
    path_to_cell,
    plan_path,
    pose_of,
    state_of,
)
from alfredmat.sim.policy import EpisodeContext, Observation, Outcome, Policy, Subgoal
from alfredmat.sim.reach import reach_failure
from alfredmat.sim.state import cell_of


def run_episode(runner: Runner, policy: Policy, ctx: EpisodeContext,
                on_subgoal: Callable[[int, MapSnapshot], None] | None = None) -> list[Outcome]:
    """Drive the episode to Stop, a limit or `max_subgoals`; returns every subgoal's outcome.

    An observing runner starts with the opening spin. `on_subgoal(k, map)` sees the map at which the
    k-th subgoal (Stop included) was issued (for --dump-observations)."""
    policy.reset(ctx)
    if runner.observe:
        runner.opening_spin()
    history: list[Outcome] = []
    while not runner.done:
        if runner.limits.max_subgoals is not None and len(history) >= runner.limits.max_subgoals:
            runner.end_reason = "max_subgoals"
            break
        sg = policy.next_subgoal(_observation(runner, ctx, history))
        if on_subgoal is not None and runner.seen is not None:
            on_subgoal(len(history), runner.snapshot())
        if sg.is_stop:
            runner.end_reason = "stop"
            break
        history.append(execute(runner, sg))
    return history


def _observation(runner: Runner, ctx: EpisodeContext, history: list[Outcome]) -> Observation:
    w = runner.world
    held = w.objects[w.held].object_type if w.held else ""
    return Observation(ctx.goal, tuple(history), runner.seen, held, w.pose)


def execute(runner: Runner, sg: Subgoal) -> Outcome:
    """Ground, navigate, interact; a failure at any stage is reported, never raised."""
    start = runner.steps
    if sg.path is not None:  # the expert's own steps: no grounding, no planning
        if not runner.walk(sg.path):
            return Outcome(sg, sg.object_id, False, "navigation interrupted", runner.steps - start)
        why = runner.step(sg.action, sg.object_id)
        return Outcome(sg, sg.object_id, why is None, why or "", runner.steps - start)
    oid = sg.object_id or ground(runner, sg)
    if oid is None and runner.seen is not None and not _seen_class(runner, sg.object_class):
        explore(runner, sg.object_class)
        oid = ground(runner, sg)
    if oid is None or (sg.object_id is not None and oid not in runner.world.objects):
        return Outcome(sg, oid, False, runner.fail(f"no {sg.object_class or 'target'} to act on"),
                       runner.steps - start)
    path = path_for(runner, sg, oid)
    if path is None:
        return Outcome(sg, oid, False, runner.fail("no path to an interaction pose"), runner.steps - start)
    if not runner.walk(path):
        return Outcome(sg, oid, False, "navigation interrupted", runner.steps - start)
    why = runner.step(sg.action, oid)
    return Outcome(sg, oid, why is None, why or "", runner.steps - start)


def ground(runner: Runner, sg: Subgoal) -> str | None:
    """The observed instance of the subgoal's class carrying the most mask mass (nearest on ties).

    Only the map is read: under noisy perception a candidate may be a false detection, which the world
    then refuses when the agent acts on it."""
    if runner.seen is None:
        return None
    w = runner.world
    cands = [oid for oid, (t, _) in runner.seen.seen.items() if t == sg.object_class and oid not in w.removed]
    if not cands:
        return None
    pos = np.array([runner.seen.seen[c][1] for c in cands])
    mass = np.zeros(len(cands))
    if sg.mask is not None:
        flat = runner.grid.flat(pos)
        mass = np.where(flat >= 0, np.asarray(sg.mask)[np.maximum(flat, 0)], 0.0)
    dist = np.hypot(pos[:, 0] - w.pose.x, pos[:, 2] - w.pose.z)
    best = min(range(len(cands)), key=lambda k: (-mass[k], dist[k], cands[k]))
    return cands[best]


def _seen_class(runner: Runner, cls: str) -> bool:
    return runner.seen is not None and any(t == cls for t, _ in runner.seen.seen.values())


EXPLORE_HORIZONS = (30, 0)  # a spin looking down at counters and floor, then one level, where mounted objects are


def explore(runner: Runner, cls: str) -> None:
    """Bounded exploration: visit spread-out waypoints, spinning at each (looking down, then level) until
    `cls` is seen."""
    w, budget = runner.world, runner.steps + runner.limits.explore_steps
    for cell in exploration_waypoints(w.reachable, cell_of(w.pose.x, w.pose.z), runner.limits.explore_waypoints):
        found = path_to_cell(w.reachable, state_of(w.pose), cell)
        if found is None or runner.steps + len(found[1]) + 3 > budget:
            continue
        if not runner.walk(found[1]):
            return
        for horizon in EXPLORE_HORIZONS:
            look = look_actions(w.pose.horizon, horizon)
            if runner.steps + len(look) + 3 > budget or not runner.walk(look):
                return
            for _ in range(3):  # with the heading it arrived at, all four
                if _seen_class(runner, cls) or runner.done:
                    return
                runner.step("RotateLeft_90")
        if _seen_class(runner, cls):
            return


def path_for(runner: Runner, sg: Subgoal, oid: str) -> tuple[str, ...] | list[str] | None:
    """Steps to the subgoal's pose, the planner's pose of a static receptacle, or the nearest pose
    from which the object is within reach and in view."""
    w = runner.world
    goal = sg.pose or w.planner_poses.get(oid)
    if goal is not None and cell_of(goal.x, goal.z) in w.reachable:
        return plan_path(w.reachable, w.pose, goal)
    cls, at = runner.believed(oid)
    found = nearest_goal(w.reachable, w.pose, lambda s: reach_failure(pose_of(s, 0), cls, at) is None)
    if found is None:
        return None
    state, moves = found
    h = horizon_towards(pose_of(state, 0), w.camera_height, at)
    return moves + look_actions(w.pose.horizon, h)
