"""A tiny hand-built symbolic world for the rule, navigation and loop tests (no real data needed)."""

from __future__ import annotations

import numpy as np

from alfredmat.alfred.geometry import Pose, VoxelGrid
from alfredmat.sim.episode import Limits, Runner
from alfredmat.sim.state import World, WorldObject


def tiny_world() -> World:
    """A 3 m × 3 m room (cells 0..12): agent at (1, 1) facing +z; a counter with an apple and a knife in
    front, a closed fridge with a mug, a microwave, a sink basin with a faucet, a lamp (off) far away."""
    objs = [
        WorldObject("CounterTop|+01.00|+00.90|+01.60", "CounterTop", (1.0, 0.9, 1.6)),
        WorldObject("Apple|+01.00|+00.95|+01.50", "Apple", (1.0, 0.95, 1.5)),
        WorldObject("Knife|+01.10|+00.92|+01.50", "Knife", (1.1, 0.92, 1.5)),
        WorldObject("Pot|+00.90|+00.95|+01.55", "Pot", (0.9, 0.95, 1.55)),
        WorldObject("Fridge|+00.60|+00.00|+01.80", "Fridge", (0.6, 0.0, 1.8)),
        WorldObject("Mug|+00.60|+01.00|+01.80", "Mug", (0.6, 1.0, 1.8)),
        WorldObject("Microwave|+01.40|+00.90|+01.90", "Microwave", (1.4, 0.9, 1.9)),
        WorldObject("Sink|+01.30|+00.80|+01.60|SinkBasin", "SinkBasin", (1.3, 0.8, 1.6)),
        WorldObject("Faucet|+01.30|+01.00|+01.80", "Faucet", (1.3, 1.0, 1.8)),
        WorldObject("DeskLamp|+02.90|+00.70|+02.90", "DeskLamp", (2.9, 0.7, 2.9)),
        WorldObject("Toaster|+01.50|+00.90|+01.50", "Toaster", (1.5, 0.9, 1.5)),
    ]
    cells = frozenset((i, j) for i in range(13) for j in range(13))
    w = World(1, {o.object_id: o for o in objs}, Pose(1.0, 1.0, 0, 30), 1.576, cells, cells)
    for child, parent in [("Apple", "CounterTop"), ("Knife", "CounterTop"), ("Pot", "CounterTop"), ("Mug", "Fridge")]:
        w.attach(oid(w, child), oid(w, parent))
    return w


def oid(w: World, cls: str) -> str:
    """The id of the (only) instance of a class."""
    return next(k for k, o in w.objects.items() if o.object_type == cls)


def runner(w: World | None = None, observe: bool = False, **limits: int) -> Runner:
    """A runner on the tiny world."""
    w = w or tiny_world()
    grid = VoxelGrid.for_reachable(np.array([(x * 0.25, z * 0.25) for x, z in w.reachable]))
    return Runner(w, grid, Limits(**limits), observe=observe)
