"""An episode's world at set-up: the reconstructed scene, corrected by what the plan proves.

Every expert action in ALFRED succeeded, so the plan is evidence about the initial state that the
scene files lack: a receptacle the expert takes from or puts into without opening it was open; an
object it picks up without opening anything cannot have been inside a closed receptacle (when that
parent was only inferred, it is re-inferred among the other receptacles); in a movable-receptacle task
whose plan never picks the object up, the object started inside the movable receptacle it carries; a
plan that never puts anything into a parent-class receptacle found its object there already.

These corrections change only the state of objects that exist anyway (open or closed, which receptacle
holds what), never which objects exist: the furniture is the floor plan's inventory, the same in every
episode of the scene (alfred/inventory.py). The plan's objectIds name pickupables by their rounded
position; `resolve_plan` maps them to the scene's ids, once, at set-up.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from alfredmat.alfred.containment import infer_parent
from alfredmat.alfred.geometry import dead_reckon
from alfredmat.alfred.layout import Layout
from alfredmat.alfred.scene import Scene, build_scene, resolve_plan
from alfredmat.alfred.trajectory import Trajectory, parse_object_id
from alfredmat.sim.state import World, world_from_scene


def expert_cells(traj: Trajectory) -> frozenset[tuple[int, int]]:
    """Lattice cells the expert stood on: walkable in THOR by construction (gen/layouts misses some)."""
    assert traj.init_pose is not None
    poses = dead_reckon(traj.init_pose, [la.action for la in traj.low])
    return frozenset((round(p.x / 0.25), round(p.z / 0.25)) for p in poses)


def episode_world(traj: Trajectory, layout: Layout, static_ids: Iterable[str] = (), use_evidence: bool = True,
                  expert_path: bool = False) -> World:
    """The world of one episode: the floor plan's furniture (`static_ids`, its inventory), the episode's
    pickupables, the plan's corrections of their initial state. The agent steps on the floor plan's
    lattice; `expert_path=True` adds the cells of the expert's own route, for the expert's replay only
    (a model navigating on them would borrow the expert's route)."""
    scene = build_scene(traj, layout, static_ids, use_evidence=use_evidence)
    ids = resolve_plan(scene.objects, traj) if use_evidence else {}  # at set-up; the world keeps these ids
    if use_evidence:
        _carried_contents(traj, scene, ids)
        _already_placed(traj, scene, ids)
    w = world_from_scene(traj, scene, expert_cells(traj) if expert_path else frozenset())
    if use_evidence:
        _open_used_receptacles(traj, scene, w, ids)
    return w


def _carried_contents(traj: Trajectory, scene: Scene, ids: dict[str, str]) -> None:
    """Movable-receptacle tasks whose plan never picks the object: it sits in the carried receptacle."""
    if traj.task_type != "pick_and_place_with_movable_recep" or traj.pddl is None:
        return
    target, mrecep = traj.pddl.object_target, traj.pddl.mrecep_target
    picked = [parse_object_id(la.object_id) for la in traj.low if la.action == "PickupObject" and la.object_id]
    if any(target in (p.object_type, p.parent_type) for p in picked):
        return
    carried = next((p for p in picked if p.object_type == mrecep), None)
    carried_id = ids.get(carried.object_id) if carried is not None else None
    if carried_id not in scene.objects:
        return
    holder = scene.objects[carried_id]
    inside = scene.of_type(target)
    if inside:
        nearest = min(inside, key=lambda o: float(np.linalg.norm(o.position - holder.position)))
        nearest.parent = holder.object_id


def _already_placed(traj: Trajectory, scene: Scene, ids: dict[str, str]) -> None:
    """A solved plan that never puts anything into a parent-class receptacle (it only slices, say):
    the object it touches started in the nearest such receptacle."""
    if traj.pddl is None or not traj.pddl.parent_target or traj.task_type == "look_at_obj_in_light":
        return
    parent_cls, target = traj.pddl.parent_target, traj.pddl.object_target
    puts = [la.receptacle_id for la in traj.low if la.action == "PutObject" and la.receptacle_id]
    if any(parent_cls in rid for rid in puts):
        return
    named = [ids.get(la.object_id) for la in traj.low if la.object_id]
    touched = [i for i in named if i in scene.objects and scene.objects[i].object_type == target]
    recs = [o for o in scene.objects.values() if parent_cls in o.object_id and o.receptacle]
    if touched and recs:
        obj = scene.objects[touched[0]]
        obj.parent = min(recs, key=lambda r: float(np.linalg.norm(r.position - obj.position))).object_id


def _open_used_receptacles(traj: Trajectory, scene: Scene, w: World, ids: dict[str, str]) -> None:
    """Open what the plan uses without opening; re-infer parents the plan shows to be wrong."""
    opened: set[str] = set()  # opened (or shown open) at some point so far
    open_now: set[str] = set()  # and not closed since
    moved: set[str] = set()  # picked up already: no longer where the set-up put it
    for la in traj.low:
        oid = ids.get(la.object_id or "")
        rid = ids.get(la.receptacle_id or "")
        oid = oid if oid in w.objects else None  # a piece does not exist before its slice
        rid = rid if rid in w.objects else None
        if la.action == "OpenObject" and oid:
            opened.add(oid)
            open_now.add(oid)
        elif la.action == "CloseObject" and oid:
            if oid not in opened:
                w.objects[oid].is_open = True
                opened.add(oid)
            open_now.discard(oid)
        elif la.action == "PutObject" and rid and rid not in opened:
            rec = w.objects[rid]
            if rec.openable and not rec.is_open:
                rec.is_open = True
        elif la.action == "PickupObject" and oid and oid not in moved:  # later pickups start elsewhere
            _free_pickup(oid, scene, w, open_now)
            moved.add(oid)


def _free_pickup(oid: str, scene: Scene, w: World, open_now: set[str]) -> None:
    parent = w.objects[oid].parent
    if parent is None or parent in open_now or not w.hidden(oid):
        return
    if oid in scene.evidence:
        w.objects[parent].is_open = True
        return
    so = scene.objects.get(oid)
    closed = {k for k, o in w.objects.items() if o.openable and not o.is_open}
    cands = [c for c in scene.receptacle_candidates() if c[0] != oid and c[0] not in closed]
    new = infer_parent(w.objects[oid].object_type, so.position if so is not None else np.array(w.objects[oid].position), cands)
    w.detach(oid)
    if new is not None:
        w.attach(oid, new)
