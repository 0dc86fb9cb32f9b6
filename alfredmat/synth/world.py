"""The symbolic state the expert plans against: where each movable object rests, what is open, held,
toggled or sliced, and which receptacle slots are free.

Initial placement happens here too: movable objects go into free slots of static receptacles that
accept them under ALFRED's rules, so every initial containment is valid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from alfredmat.alfred.vocab import accepts
from alfredmat.synth.rooms import Room, Static, fmt_id

ABOVE_M = 0.05  # an object inside a movable receptacle rests this far above its pivot


class PlanError(RuntimeError):
    """The expert could not act under THOR's rules (the episode is then redrawn)."""


@dataclass
class Thing:
    """A movable (pickupable) object: id fixed at set-up, current position and parent receptacle."""

    object_id: str
    cls: str
    position: np.ndarray
    parent: str
    name: str
    yaw: float = 0.0
    sliced: bool = False


@dataclass
class World:
    """Room statics plus the episode's movable objects and their states."""

    room: Room
    names: dict[str, str]
    things: dict[str, Thing] = field(default_factory=dict)
    used: dict[str, set[int]] = field(default_factory=dict)  # static id -> occupied slot indices
    opened: set[str] = field(default_factory=set)
    held: str | None = None

    def __post_init__(self) -> None:
        self.statics: dict[str, Static] = {s.object_id: s for s in self.room.statics}

    def position(self, object_id: str) -> np.ndarray:
        """Current position of any object."""
        if object_id in self.things:
            return self.things[object_id].position
        return self.statics[object_id].position

    def cls(self, object_id: str) -> str:
        return self.things[object_id].cls if object_id in self.things else self.statics[object_id].cls

    def host(self, object_id: str) -> Static:
        """The static at the root of an object's containment chain (the place to stand at)."""
        while object_id in self.things:
            object_id = self.things[object_id].parent
            if not object_id:
                raise PlanError("held objects have no host")
        return self.statics[object_id]

    def free_slot(self, static: Static, rng: np.random.Generator | None = None) -> int:
        """A free slot index of a static receptacle (random if `rng`, else the first)."""
        free = [k for k in range(len(static.slots)) if k not in self.used.setdefault(static.object_id, set())]
        if not free:
            raise PlanError(f"{static.object_id} is full")
        return free[int(rng.integers(len(free)))] if rng is not None else free[0]

    def rest_in(self, object_id: str, receptacle: str, rng: np.random.Generator | None = None) -> None:
        """Move an object (and what it contains) into a receptacle, updating slots."""
        thing = self.things[object_id]
        if receptacle in self.statics:
            static = self.statics[receptacle]
            k = self.free_slot(static, rng)
            self.used[receptacle].add(k)
            thing.position = np.array(static.slots[k])
        else:
            thing.position = self.things[receptacle].position + np.array([0.0, ABOVE_M, 0.0])
        thing.parent = receptacle
        for other in self.things.values():
            if other.parent == object_id:
                other.position = thing.position + np.array([0.0, ABOVE_M, 0.0])

    def lift(self, object_id: str) -> None:
        """Take an object out of its receptacle (into the agent's hand)."""
        thing = self.things[object_id]
        if thing.parent in self.statics:
            slots = self.statics[thing.parent].slots
            k = next(i for i, s in enumerate(slots) if np.allclose(s, thing.position))
            self.used[thing.parent].discard(k)
        thing.parent = ""

    def spawn(self, cls: str, static: Static, rng: np.random.Generator) -> str:
        """Create a movable object of `cls` in a free slot of `static`; returns its objectId."""
        if not accepts(static.cls, cls):
            raise PlanError(f"{static.cls} does not accept {cls}")
        k = self.free_slot(static, rng)
        pos = np.array(static.slots[k])
        object_id = fmt_id(cls, pos)
        if object_id in self.things:
            raise PlanError(f"duplicate id {object_id}")
        self.used[static.object_id].add(k)
        yaw = float(rng.choice([0.0, 90.0, 180.0, 270.0]))
        self.things[object_id] = Thing(object_id, cls, pos, static.object_id, self.names[cls], yaw)
        return object_id
