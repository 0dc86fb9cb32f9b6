"""The objects of an episode's scene, reconstructed from the trajectory and gen/layouts.

Sources: openable.json (static receptacles), the floor plan's static-object inventory (furniture that
any plan of this floor plan touched: alfred/inventory.py, the same for every episode of the scene),
object_poses (every pickupable at set-up; its ids are rebuilt from the positions, which match the real
ids within 1 cm) and, for initial containment only, the plan's coordinateReceptacleObjectId. The
episode's own plan never adds an object: a Faucet that appeared only in clean tasks would tell a model
the task. Walls, floors and furniture no plan touched are unknown.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from alfredmat.alfred.containment import infer_parent
from alfredmat.alfred.layout import Layout
from alfredmat.alfred.trajectory import ObjectRef, Trajectory, parse_object_id
from alfredmat.alfred.vocab import OPENABLE, ClassAffordances

_MATCH_M = 0.02  # object_poses positions match objectIds within 1 cm (measured); allow rounding


@dataclass
class SceneObject(ClassAffordances):
    """One object instance; `position` is its pivot (x, y, z) in metres."""

    object_id: str
    object_type: str
    position: np.ndarray
    parent: str | None = None  # receptacle objectId it starts in/on


@dataclass
class Scene:
    """All known objects of one episode, keyed by objectId, with their initial containment."""

    layout: Layout
    objects: dict[str, SceneObject] = field(default_factory=dict)
    evidence: dict[str, str] = field(default_factory=dict)  # object → receptacle, from the plan

    def add(self, ref: ObjectRef) -> SceneObject:
        """Add an object by its parsed id (idempotent)."""
        if ref.object_id not in self.objects:
            self.objects[ref.object_id] = SceneObject(ref.object_id, ref.object_type, np.array(ref.position))
        return self.objects[ref.object_id]

    def of_type(self, object_type: str) -> list[SceneObject]:
        """Instances of a class, in id order."""
        return [o for o in self.objects.values() if o.object_type == object_type]

    def receptacle_candidates(self) -> list[tuple[str, str, np.ndarray]]:
        """(id, class, pivot) of every receptacle, for containment inference."""
        return [(o.object_id, o.object_type, o.position) for o in self.objects.values() if o.receptacle]


def format_object_id(object_type: str, position: tuple[float, float, float]) -> str:
    """THOR's objectId for a class at a position: `Type|+x.xx|+y.yy|+z.zz`."""
    return "|".join([object_type] + [f"{v:+06.2f}" for v in position])


def build_scene(traj: Trajectory, layout: Layout, static_ids: Iterable[str] = (),
                use_evidence: bool = True) -> Scene:
    """Reconstruct the scene at set-up from the floor plan's furniture (`static_ids`: its inventory) and
    the episode's object_poses; `use_evidence=False` withholds the plan's containment hints (to measure
    the inference against them)."""
    scene = Scene(layout)
    for oid in layout.openable:
        scene.add(parse_object_id(oid))
    for oid in static_ids:
        scene.add(parse_object_id(oid))
    _add_posed(scene, traj)
    _add_evidence(scene, traj)
    _assign_parents(scene, use_evidence)
    return scene


def _add_posed(scene: Scene, traj: Trajectory) -> None:
    for p in traj.object_poses:
        oid = format_object_id(p.object_type, p.position)
        if oid not in scene.objects:
            scene.objects[oid] = SceneObject(oid, p.object_type, np.array(p.position))


def resolve_id(objects: Mapping[str, Any], object_id: str) -> str | None:
    """The id under which `objects` (scene or world objects, at set-up) holds an object a plan names.

    Static objects keep their exact ids; a pickupable's id was rebuilt from object_poses, so the plan's
    id is matched by class within 2 cm of its set-up position; a sliced piece `<whole>|AppleSliced_3`
    is named after its whole object (it need not exist yet: pieces appear when the whole is sliced).
    Resolve at set-up: the ids name set-up positions, and objects move.
    """
    if object_id in objects:
        return object_id
    ref = parse_object_id(object_id)
    if ref.object_type != ref.parent_type and object_id.count("|") == 4:
        whole = resolve_id(objects, object_id.rsplit("|", 1)[0])
        return f"{whole}|{object_id.rsplit('|', 1)[1]}" if whole else None
    pos = np.array(ref.position)
    near = [(float(np.abs(np.asarray(o.position) - pos).max()), k) for k, o in objects.items()
            if o.object_type == ref.object_type]
    near = [n for n in near if n[0] <= _MATCH_M]
    return min(near)[1] if near else None


def resolve_plan(objects: Mapping[str, Any], traj: Trajectory) -> dict[str, str]:
    """Every objectId the plan names → the scene's id (resolved at set-up); unmatched ids are left out."""
    out: dict[str, str] = {}
    for la in traj.low:
        for oid in (la.object_id, la.receptacle_id):
            if oid and oid not in out:
                got = resolve_id(objects, oid)
                if got is not None:
                    out[oid] = got
    return out


def _add_evidence(scene: Scene, traj: Trajectory) -> None:
    """Record each picked object's source receptacle from coordinateReceptacleObjectId."""
    for h in traj.high:
        if h.action != "PickupObject":
            continue
        obj_id, coord = h.planner.get("objectId"), h.planner.get("coordinateReceptacleObjectId")
        if not (isinstance(obj_id, str) and isinstance(coord, list) and len(coord) == 2):
            continue
        if obj_id.count("|") == 4 and parse_object_id(obj_id).object_type.endswith("Sliced"):
            obj_id = obj_id.rsplit("|", 1)[0]  # a piece's source receptacle is where its whole object was
        oid = resolve_id(scene.objects, obj_id) if "|" in obj_id else None
        if oid is None or oid in scene.evidence:
            continue
        rec = match_receptacle(scene, str(coord[0]), coord[1])
        if rec is not None:
            scene.evidence[oid] = rec


def match_receptacle(scene: Scene, cls: str, coords: list) -> str | None:
    """The scene receptacle named by a planner coordinate ([x, x, z, z, y, y] in quarter metres)."""
    try:
        pos = np.array([coords[0], coords[4], coords[2]], dtype=np.float64) / 4.0
    except (IndexError, TypeError, ValueError):
        return None
    same = scene.of_type(cls)
    if not same:
        return None
    best = min(same, key=lambda o: float(np.linalg.norm(o.position - pos)))
    return best.object_id if np.linalg.norm(best.position - pos) < 0.6 else None


def _assign_parents(scene: Scene, use_evidence: bool) -> None:
    candidates = scene.receptacle_candidates()
    for o in scene.objects.values():
        if not o.pickupable:
            continue
        if use_evidence and o.object_id in scene.evidence:
            o.parent = scene.evidence[o.object_id]
        else:
            o.parent = infer_parent(o.object_type, o.position,
                                    [c for c in candidates if c[0] != o.object_id])


def hidden_ids(scene: Scene, open_ids: set[str], parents: dict[str, str | None] | None = None) -> set[str]:
    """Objects inside a closed openable receptacle (hidden from view)."""
    parents = parents if parents is not None else {k: o.parent for k, o in scene.objects.items()}
    out = set()
    for oid, parent in parents.items():
        if parent and parent not in open_ids and scene.objects.get(parent) is not None \
                and scene.objects[parent].object_type in OPENABLE:
            out.add(oid)
    return out
