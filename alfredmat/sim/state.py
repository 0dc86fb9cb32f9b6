"""World state of one symbolic episode: objects, containment, the held object and the wrapper sets.

Containment is kept in both directions (`parent` and `contents`, AI2-THOR's parentReceptacles and
receptacleObjectIds) and changed only through `attach` / `detach`, so the two never disagree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from alfredmat.alfred.geometry import Camera, Pose
from alfredmat.alfred.scene import Scene
from alfredmat.alfred.trajectory import Trajectory
from alfredmat.alfred.vocab import OPENABLE, ClassAffordances

Vec3 = tuple[float, float, float]

# THOR opens and closes laptops too (ALFRED's constants omit them). Boxes and laptops start open: over
# all train + valid plans the expert's first interaction with every Box is a PutObject and with every
# Laptop a CloseObject, while every Cabinet, Drawer, Fridge, Microwave and Safe is opened first (measured).
SIM_OPENABLE = OPENABLE | {"Laptop"}
STARTS_OPEN = frozenset({"Box", "Laptop"})

# THOR's "dirtyable" classes: made dirty when a clean task sets the scene up with dirty_and_empty.
DIRTYABLE = frozenset({"Bowl", "Cloth", "Cup", "Mug", "Pan", "Plate", "Pot", "Bed", "Mirror"})


@dataclass
class WorldObject(ClassAffordances):
    """One object instance and its THOR state flags; `position` is its pivot in metres."""

    object_id: str
    object_type: str
    position: Vec3
    parent: str | None = None
    contents: list[str] = field(default_factory=list)
    is_open: bool = False
    is_toggled: bool = False
    is_sliced: bool = False
    is_dirty: bool = False

    @property
    def openable(self) -> bool:
        """THOR's openable flag, by class (laptops included)."""
        return self.object_type in SIM_OPENABLE


@dataclass
class World:
    """Everything the rules read and change.

    `floor` is the floor plan's walkable lattice as the scene files give it (gen/layouts, plus the start
    cell joined to it): the floor an agent can see. `reachable` is where the agent may step: the floor,
    and for a policy that replays the expert's own path, the cells of that path (gen/layouts misses
    12% of them). Cells are (round(x/0.25), round(z/0.25)).
    """

    scene_num: int
    objects: dict[str, WorldObject]
    pose: Pose
    camera_height: float
    reachable: frozenset[tuple[int, int]]
    floor: frozenset[tuple[int, int]] = frozenset()
    held: str | None = None
    heated: set[str] = field(default_factory=set)
    cooled: set[str] = field(default_factory=set)
    cleaned: set[str] = field(default_factory=set)
    removed: set[str] = field(default_factory=set)  # sliced originals, gone from THOR's metadata
    planner_poses: dict[str, Pose] = field(default_factory=dict)  # openable.json interaction poses

    def camera(self) -> Camera:
        """The agent's camera at its current pose."""
        return Camera(self.pose, self.camera_height)

    def attach(self, oid: str, parent_id: str) -> None:
        """Put `oid` in or on `parent_id` (leaving any previous parent)."""
        self.detach(oid)
        self.objects[oid].parent = parent_id
        self.objects[parent_id].contents.append(oid)

    def detach(self, oid: str) -> None:
        """Take `oid` out of its receptacle, if any."""
        o = self.objects[oid]
        if o.parent is not None:
            self.objects[o.parent].contents.remove(oid)
            o.parent = None

    def move(self, oid: str, position: Vec3) -> None:
        """Move an object and, rigidly, everything it holds."""
        o = self.objects[oid]
        dx, dy, dz = (position[i] - o.position[i] for i in range(3))
        for cid in self.subtree(oid):
            p = self.objects[cid].position
            self.objects[cid].position = (p[0] + dx, p[1] + dy, p[2] + dz)

    def subtree(self, oid: str) -> list[str]:
        """`oid` and everything inside it, recursively."""
        out, todo = [], [oid]
        while todo:
            cur = todo.pop()
            out.append(cur)
            todo.extend(self.objects[cur].contents)
        return out

    def hidden(self, oid: str) -> bool:
        """Inside a closed openable receptacle (at any depth): THOR neither shows nor lets one touch it."""
        parent = self.objects[oid].parent
        while parent is not None:
            p = self.objects[parent]
            if p.openable and not p.is_open:
                return True
            parent = p.parent
        return False

    def in_hand(self, oid: str) -> bool:
        """Held, or inside the held object."""
        cur: str | None = oid
        while cur is not None:
            if cur == self.held:
                return True
            cur = self.objects[cur].parent
        return False


def cell_of(x: float, z: float) -> tuple[int, int]:
    """The lattice cell of a floor position."""
    return round(x / 0.25), round(z / 0.25)


def floor_cells(layout_xz: np.ndarray, start: Pose) -> frozenset[tuple[int, int]]:
    """gen/layouts' lattice and the start cell, joined to it: the agent stands there, yet the layout
    misses the start cell in 84 of 506 valid trajectories, up to 7 cells away from it
    (test_start_cells_that_gen_layouts_misses). The join is an L-shaped lattice path (x first) to the nearest layout cell."""
    cells = {cell_of(float(x), float(z)) for x, z in layout_xz}
    s = cell_of(start.x, start.z)
    if s in cells or not cells:
        return frozenset(cells | {s})
    tx, tz = min(cells, key=lambda c: (abs(c[0] - s[0]) + abs(c[1] - s[1]), c))
    path = [(x, s[1]) for x in _span(s[0], tx)] + [(tx, z) for z in _span(s[1], tz)]
    return frozenset(cells | set(path))


def _span(a: int, b: int) -> range:
    return range(a, b + 1) if b >= a else range(a, b - 1, -1)


def world_from_scene(traj: Trajectory, scene: Scene, extra_cells: frozenset[tuple[int, int]] = frozenset()) -> World:
    """The world at set-up: scene objects in their (evidenced or inferred) parents, openables closed,
    lamps as `object_toggles` says, dirtyables dirty in clean tasks; `extra_cells` may be stepped on
    but are not floor the agent sees (the expert's own path, for replaying it)."""
    toggles = dict(traj.object_toggles)
    objects = {oid: WorldObject(oid, so.object_type, tuple(float(v) for v in so.position),  # type: ignore[arg-type]
                                is_toggled=toggles.get(so.object_type, False),
                                is_open=so.object_type in STARTS_OPEN,
                                is_dirty=traj.dirty_and_empty and so.object_type in DIRTYABLE)
               for oid, so in scene.objects.items()}
    assert traj.init_pose is not None
    floor = floor_cells(scene.layout.reachable, traj.init_pose)
    w = World(traj.scene_num, objects, traj.init_pose, traj.camera_height, floor | extra_cells, floor,
              planner_poses=dict(scene.layout.openable))
    for oid, so in scene.objects.items():
        if so.parent in objects and not _would_cycle(w, oid, so.parent):
            w.attach(oid, so.parent)
    return w


def _would_cycle(w: World, oid: str, parent: str) -> bool:
    cur: str | None = parent
    while cur is not None:
        if cur == oid:
            return True
        cur = w.objects[cur].parent
    return False
