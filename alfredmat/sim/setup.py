"""An episode's world at set-up: the reconstructed scene, corrected by what the plan proves.

Every expert action in ALFRED succeeded, so the plan is evidence about the initial state that the
scene files lack: a receptacle the expert takes from or puts into without opening it was open; an
object it picks up without opening anything cannot have been inside a closed receptacle (when that
parent was only inferred, it is re-inferred among the other receptacles); a sliced piece's source
receptacle is where the whole object stood; in a movable-receptacle task
whose plan never picks the object up, the object started inside the movable receptacle it carries; a
plan that never puts anything into a parent-class receptacle found its object there already.
"""

from __future__ import annotations

import numpy as np

from alfredmat.alfred.containment import infer_parent
from alfredmat.alfred.layout import Layout
from alfredmat.alfred.scene import Scene, build_scene
from alfredmat.alfred.trajectory import Trajectory, parse_object_id
from alfredmat.sim.expert import expert_cells
from alfredmat.sim.state import World, world_from_scene


def episode_world(traj: Trajectory, layout: Layout, use_evidence: bool = True) -> World:
    """The world of one episode: scene objects, plan corrections, reachable = layout ∪ expert's cells."""
    scene = build_scene(traj, layout, use_evidence=use_evidence)
    if use_evidence:
        _slice_evidence(scene)
        _carried_contents(traj, scene)
        _already_placed(traj, scene)
    w = world_from_scene(traj, scene, expert_cells(traj))
    if use_evidence:
        _open_used_receptacles(traj, scene, w)
    return w


def _slice_evidence(scene: Scene) -> None:
    """A piece's source receptacle (the plan picks pieces, not the whole) is where the whole object was."""
    for oid, rec in scene.evidence.items():
        ref = parse_object_id(oid)
        whole = oid.rsplit("|", 1)[0]
        if ref.object_type != ref.parent_type and whole in scene.objects and whole not in scene.evidence:
            scene.objects[whole].parent = rec


def _carried_contents(traj: Trajectory, scene: Scene) -> None:
    """Movable-receptacle tasks whose plan never picks the object: it sits in the carried receptacle."""
    if traj.task_type != "pick_and_place_with_movable_recep" or traj.pddl is None:
        return
    target, mrecep = traj.pddl.object_target, traj.pddl.mrecep_target
    picked = [parse_object_id(la.object_id) for la in traj.low if la.action == "PickupObject" and la.object_id]
    if any(target in (p.object_type, p.parent_type) for p in picked):
        return
    carried = next((p for p in picked if p.object_type == mrecep), None)
    if carried is None or carried.object_id not in scene.objects:
        return
    holder = scene.objects[carried.object_id]
    inside = scene.of_type(target)
    if inside:
        nearest = min(inside, key=lambda o: float(np.linalg.norm(o.position - holder.position)))
        nearest.parent = holder.object_id


def _already_placed(traj: Trajectory, scene: Scene) -> None:
    """A solved plan that never puts anything into a parent-class receptacle (it only slices, say):
    the object it touches started in the nearest such receptacle."""
    if traj.pddl is None or not traj.pddl.parent_target or traj.task_type == "look_at_obj_in_light":
        return
    parent_cls, target = traj.pddl.parent_target, traj.pddl.object_target
    puts = [la.receptacle_id for la in traj.low if la.action == "PutObject" and la.receptacle_id]
    if any(parent_cls in rid for rid in puts):
        return
    touched = [la.object_id for la in traj.low if la.object_id and la.object_id in scene.objects
               and scene.objects[la.object_id].object_type == target]
    recs = [o for o in scene.objects.values() if parent_cls in o.object_id and o.receptacle]
    if touched and recs:
        obj = scene.objects[touched[0]]
        obj.parent = min(recs, key=lambda r: float(np.linalg.norm(r.position - obj.position))).object_id


def _open_used_receptacles(traj: Trajectory, scene: Scene, w: World) -> None:
    """Open what the plan uses without opening; re-infer parents the plan shows to be wrong."""
    opened: set[str] = set()
    for la in traj.low:
        if la.action == "OpenObject" and la.object_id:
            opened.add(la.object_id)
        elif la.action == "CloseObject" and la.object_id in w.objects and la.object_id not in opened:
            w.objects[la.object_id].is_open = True
            opened.add(la.object_id)
        elif la.action == "PutObject" and la.receptacle_id in w.objects and la.receptacle_id not in opened:
            rec = w.objects[la.receptacle_id]
            if rec.openable and not rec.is_open:
                rec.is_open = True
        elif la.action == "PickupObject" and la.object_id in w.objects:
            _free_pickup(la.object_id, scene, w, opened)


def _free_pickup(oid: str, scene: Scene, w: World, opened: set[str]) -> None:
    parent = w.objects[oid].parent
    if parent is None or parent in opened or not w.hidden(oid):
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
