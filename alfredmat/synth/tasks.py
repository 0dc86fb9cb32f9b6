"""Task sampling, episode set-up and the expert script of each of ALFRED's seven task types.

A task is drawn only among parameter combinations the room can honour under ALFRED's receptacle
rules; the objects the task needs are then placed, distractors added, and the expert script run.
Any `PlanError` (a full receptacle, an unlucky view) redraws the episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from alfredmat.alfred.geometry import Pose
from alfredmat.alfred.vocab import (
    CLEANABLE,
    COOLABLE,
    HEATABLE,
    MOVABLE_RECEPTACLES,
    OPENABLE,
    PICKUPABLE,
    accepts,
)
from alfredmat.synth.expert import Expert
from alfredmat.synth.rooms import Room, Static
from alfredmat.synth.world import PlanError, World

SLICE_TARGETS = ("Apple", "Bread", "Lettuce", "Potato", "Tomato")
MRECEPS = ("Bowl", "Cup", "Mug", "Plate", "Pan", "Pot")
SLICEABLE_TASKS = frozenset({"pick_and_place_simple", "pick_clean_then_place_in_recep",
                             "pick_heat_then_place_in_recep", "pick_cool_then_place_in_recep",
                             "pick_and_place_with_movable_recep"})
KEEP_EMPTY = frozenset({"Microwave", "SinkBasin"})  # dirty_and_empty: appliances start empty


@dataclass(frozen=True)
class TaskSpec:
    """pddl_params of one task."""

    task_type: str
    obj: str
    sliced: bool = False
    parent: str = ""
    mrecep: str = ""
    toggle: str = ""

    @property
    def actual(self) -> str:
        """The class the goal is about (`AppleSliced` for a sliced apple)."""
        return self.obj + "Sliced" if self.sliced else self.obj

    def folder(self, scene_num: int) -> str:
        """ALFRED's task folder name."""
        last = self.parent or self.toggle or "None"
        return f"{self.task_type}-{self.actual}-{self.mrecep or 'None'}-{last}-{scene_num}"


@dataclass
class Episode:
    """One generated demonstration, before it is written out."""

    spec: TaskSpec
    start: Pose
    object_poses: list[dict[str, Any]]
    high: list[dict[str, Any]]
    low: list[dict[str, Any]]
    random_seed: int
    roles: dict[str, Any] = field(default_factory=dict)


def _clash(*names: str) -> bool:
    """Whether one class name contains another (ALFRED's goal check matches id substrings)."""
    ns = [n for n in names if n]
    return any(a != b and a in b for a in ns for b in ns)


def target_excludes(spec: TaskSpec) -> set[str]:
    """Static classes a task's target may not start in: its parent, a bin, the fridge it is to cool in."""
    return {spec.parent, "GarbageCan"} | ({"Fridge"} if spec.task_type == "pick_cool_then_place_in_recep" else set())


def _host_classes(room: Room, cls: str, exclude: set[str], closed_ok: bool = True) -> set[str]:
    return {s.cls for s in room.statics if s.receptacle and accepts(s.cls, cls) and s.cls not in exclude
            and s.cls not in KEEP_EMPTY and (closed_ok or s.cls not in OPENABLE)}


def _parents(room: Room, actual: str, exclude: set[str]) -> list[str]:
    return sorted({s.cls for s in room.statics if s.receptacle and accepts(s.cls, actual)} - exclude)


def candidates(room: Room, task_type: str, sliced: bool, targets_per_kind: int = 0) -> list[TaskSpec]:
    """Every task of a type (and slicing) that this room supports, in a fixed order; with
    `targets_per_kind`, only tasks whose target is one of the first that many pickupable classes of the
    room kind's pool."""
    pool = [c for c in room.kind.pool if c in PICKUPABLE]
    have = room.classes()
    if sliced and (task_type not in SLICEABLE_TASKS or "Knife" not in pool
                   or not _host_classes(room, "Knife", set(), closed_ok=False)):
        return []
    targets = pool[:targets_per_kind] if targets_per_kind else pool
    objs = [o for o in targets if o in SLICE_TARGETS] if sliced else targets
    out: list[TaskSpec] = []
    for o in objs:
        act = o + "Sliced" if sliced else o
        if not _host_classes(room, o, set(), closed_ok=not sliced):
            continue
        out += _specs_for(room, task_type, o, act, sliced, pool, have)
    return [t for t in out if not _clash(t.obj, t.parent, t.mrecep, t.toggle)
            and _host_classes(room, t.obj, target_excludes(t), closed_ok=not sliced)]


def _specs_for(room: Room, tt: str, o: str, act: str, sliced: bool, pool: list[str], have: set[str]) -> list[TaskSpec]:
    """Tasks of type `tt` about object `o` (class `act` once sliced)."""
    if tt in ("pick_and_place_simple", "pick_two_obj_and_place"):
        return [TaskSpec(tt, o, sliced, p) for p in _parents(room, act, set())]
    if tt == "look_at_obj_in_light":
        return [TaskSpec(tt, o, toggle=t) for t in ("DeskLamp", "FloorLamp") if t in have]
    rule = {"pick_clean_then_place_in_recep": ("SinkBasin", CLEANABLE),
            "pick_heat_then_place_in_recep": ("Microwave", HEATABLE),
            "pick_cool_then_place_in_recep": ("Fridge", COOLABLE)}
    if tt in rule:
        appliance, group = rule[tt]
        if appliance not in have or act not in group or not accepts(appliance, act):
            return []
        return [TaskSpec(tt, o, sliced, p) for p in _parents(room, act, {appliance})]
    if o in MOVABLE_RECEPTACLES:
        return []
    return [TaskSpec(tt, o, sliced, p, mrecep=m) for m in MRECEPS if m in pool and accepts(m, act)
            for p in _parents(room, m, set()) if _host_classes(room, m, {p}, closed_ok=False)]


def _pick(rng: np.random.Generator, items: list[Any]) -> Any:
    if not items:
        raise PlanError("nothing to choose from")
    return items[int(rng.integers(len(items)))]


def _spawn_on(rng: np.random.Generator, world: World, cls: str, exclude: set[str], closed_ok: bool,
              avoid: frozenset[str] = frozenset()) -> str:
    """Place one object of `cls` on a random compatible static (not of an excluded class)."""
    hosts = [s for s in world.room.statics if s.cls in _host_classes(world.room, cls, exclude, closed_ok)
             and s.object_id not in avoid
             and len(world.used.get(s.object_id, ())) < len(s.slots)]
    return world.spawn(cls, _pick(rng, hosts), rng)


def populate(rng: np.random.Generator, room: Room, spec: TaskSpec, names: dict[str, str]) -> tuple[World, dict]:
    """The episode's initial state: the task's objects, then distractors; returns (world, roles)."""
    w = World(room, names)
    parent = _pick(rng, [s for s in room.of_class(spec.parent) if len(s.slots) >= 3]) if spec.parent else None
    keep = frozenset({parent.object_id}) if parent else frozenset()
    excl = target_excludes(spec)
    n = 2 if spec.task_type == "pick_two_obj_and_place" else 1
    roles: dict[str, Any] = {"parent": parent.object_id if parent else ""}
    roles["targets"] = [_spawn_on(rng, w, spec.obj, excl, not spec.sliced, keep) for _ in range(n)]
    if spec.mrecep:
        roles["mrecep"] = _spawn_on(rng, w, spec.mrecep, {spec.parent, "GarbageCan"}, False, keep)
    if spec.sliced:
        roles["knife"] = _spawn_on(rng, w, "Knife", set(), False, keep)
        roles["knife_home"] = w.things[roles["knife"]].parent
    for cls in _distractor_classes(rng, room, spec):
        try:
            _spawn_on(rng, w, cls, set(), True, keep)
        except PlanError:
            pass
    return w, roles


def _distractor_classes(rng: np.random.Generator, room: Room, spec: TaskSpec) -> list[str]:
    """A few other pool classes, none confusable with the task's classes by substring."""
    pool = [c for c in room.kind.pool if c not in (spec.obj, spec.mrecep)
            and not _clash(c, spec.obj, spec.parent, spec.mrecep)]
    k = int(rng.integers(3, 9))
    return [pool[int(i)] for i in rng.choice(len(pool), size=min(k, len(pool)), replace=False)]


def _static_of(room: Room, cls: str) -> Static:
    statics = room.of_class(cls)
    if not statics:
        raise PlanError(f"no {cls} in the room")
    return statics[0]


def script(ex: Expert, spec: TaskSpec, roles: dict[str, Any]) -> None:
    """The expert's subgoal sequence for a task (ALFRED's task templates)."""
    room, tt = ex.world.room, spec.task_type
    target = roles["targets"][0]
    if spec.sliced:
        ex.pickup(roles["knife"])
        target = ex.slice(target)
        ex.put(roles["knife_home"])
    ex.pickup(target)
    if tt == "look_at_obj_in_light":
        ex.toggle(_static_of(room, spec.toggle).object_id)
        return ex.end()
    if tt == "pick_clean_then_place_in_recep":
        ex.clean(_static_of(room, "SinkBasin").object_id)
    elif tt == "pick_heat_then_place_in_recep":
        ex.heat(_static_of(room, "Microwave").object_id)
    elif tt == "pick_cool_then_place_in_recep":
        ex.cool(_static_of(room, "Fridge").object_id)
    elif tt == "pick_and_place_with_movable_recep":
        ex.put(roles["mrecep"])
        ex.pickup(roles["mrecep"])
    ex.put(roles["parent"])
    if tt == "pick_two_obj_and_place":
        ex.pickup(roles["targets"][1])
        ex.put(roles["parent"])
    ex.end()


def object_poses(world: World) -> list[dict[str, Any]]:
    """`scene.object_poses`: every movable object's name, position and rotation at set-up."""
    out = []
    for t in world.things.values():
        pos = {k: round(float(v), 6) for k, v in zip("xyz", t.position)}
        out.append({"objectName": t.name, "position": pos, "rotation": {"x": 0.0, "y": t.yaw, "z": 0.0}})
    return out


def start_pose(rng: np.random.Generator, room: Room) -> Pose:
    """A random lattice point and heading, horizon 30 (ALFRED's init_action)."""
    i, j = sorted(room.reachable)[int(rng.integers(len(room.reachable)))]
    return Pose(i * 0.25, j * 0.25, 90 * int(rng.integers(4)), 30)


def make_episode(rng: np.random.Generator, room: Room, spec: TaskSpec, names: dict[str, str]) -> Episode:
    """Set up a task and run its expert; raises PlanError if this draw does not work out."""
    world, roles = populate(rng, room, spec, names)
    poses = object_poses(world)
    start = start_pose(rng, room)
    ex = Expert(world, start)
    ex.piece_index = int(rng.integers(1, 3))  # Apple leaves two pieces, the fewest of any class
    script(ex, spec, roles)
    if not ex.low or ex.high[0]["discrete_action"]["action"] != "GotoLocation":
        raise PlanError("the episode starts where its first interaction is")
    return Episode(spec, start, poses, ex.high, ex.low, int(rng.integers(2**31)), roles)
