"""Navigation on the reachable 0.25 m lattice: A* between poses, the nearest interaction pose of an
object, and the waypoints of a bounded exploration. Every returned action is one low-level step.

States are (ix, iz, r): lattice cell and quarter turn (0 = +z, 1 = +x). Looks are appended at the end
(horizon does not interact with position), so a path's length is exactly its step count.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import lru_cache

from alfredmat.alfred.geometry import Pose

Cell = tuple[int, int]
State = tuple[int, int, int]
_DIRS = ((0, 1), (1, 0), (0, -1), (-1, 0))
HORIZONS = (-30, -15, 0, 15, 30, 45, 60)


def state_of(p: Pose) -> State:
    """The lattice state of a pose."""
    return round(p.x / 0.25), round(p.z / 0.25), (p.rotation // 90) % 4


def pose_of(s: State, horizon: int) -> Pose:
    """The pose of a lattice state at a horizon."""
    return Pose(s[0] * 0.25, s[1] * 0.25, s[2] * 90, horizon)


def _neighbours(cells: frozenset[Cell], s: State) -> Iterable[tuple[str, State]]:
    x, z, r = s
    dx, dz = _DIRS[r]
    if (x + dx, z + dz) in cells:
        yield "MoveAhead_25", (x + dx, z + dz, r)
    yield "RotateLeft_90", (x, z, (r - 1) % 4)
    yield "RotateRight_90", (x, z, (r + 1) % 4)


def look_actions(h_from: int, h_to: int) -> list[str]:
    """LookDown/LookUp steps from one horizon to another (15° each)."""
    n = (h_to - h_from) // 15
    return ["LookDown_15"] * n if n > 0 else ["LookUp_15"] * -n


@lru_cache(maxsize=65536)
def plan_path(cells: frozenset[Cell], start: Pose, goal: Pose) -> tuple[str, ...] | None:
    """Shortest action sequence from `start` to `goal` (A*, unit costs), or None when unreachable."""
    s0, g = state_of(start), state_of(goal)
    if g[:2] not in cells:
        return None
    moves = _astar(cells, s0, g)
    return None if moves is None else tuple(moves + look_actions(start.horizon, goal.horizon))


def _astar(cells: frozenset[Cell], s0: State, g: State) -> list[str] | None:
    def h(s: State) -> int:
        return abs(s[0] - g[0]) + abs(s[1] - g[1]) + (s[2] != g[2])

    came: dict[State, tuple[State, str] | None] = {s0: None}
    cost = {s0: 0}
    heap = [(h(s0), 0, s0)]
    while heap:
        _, c, s = heapq.heappop(heap)
        if s == g:
            return _unwind(came, s)
        if c > cost[s]:
            continue
        for action, n in _neighbours(cells, s):
            if c + 1 < cost.get(n, 1 << 30):
                cost[n], came[n] = c + 1, (s, action)
                heapq.heappush(heap, (c + 1 + h(n), c + 1, n))
    return None


def _unwind(came: dict, s: State) -> list[str]:
    out = []
    while came[s] is not None:
        s, action = came[s]
        out.append(action)
    return out[::-1]


@dataclass(frozen=True)
class _Lattice:
    """A floor plan's states as integers, 4 · (its cell's index) + quarter turn, and the state that
    MoveAhead_25 leads to (−1 where the cell ahead is not on the plan): the breadth-first search runs on
    these rather than on tuples, dicts and a generator per state. `extra` is a start cell off the plan (the
    subgoal mode hands over on the expert's own cells): its states exist, but no move leads into it, as in
    `_neighbours`."""

    states: tuple[State, ...]
    ahead: tuple[int, ...]
    index: dict[Cell, int]


@lru_cache(maxsize=256)
def _lattice(cells: frozenset[Cell], extra: Cell | None) -> _Lattice:
    order = sorted(cells) + ([extra] if extra is not None else [])
    index = {c: k for k, c in enumerate(order)}
    states, ahead = [], []
    for x, z in order:
        for r, (dx, dz) in enumerate(_DIRS):
            states.append((x, z, r))
            nxt = (x + dx, z + dz)
            ahead.append(4 * index[nxt] + r if nxt in cells else -1)
    return _Lattice(tuple(states), tuple(ahead), index)


_ACTIONS = ("MoveAhead_25", "RotateLeft_90", "RotateRight_90")  # in _neighbours' order


def _search(cells: frozenset[Cell], s0: State, goal_test: Callable[[_Lattice], Callable[[int], bool]],
            max_states: int) -> tuple[State, list[str]] | None:
    """Breadth-first search from s0 over integer states in `_neighbours`' order, so that it finds the
    state and moves a search over tuples finds; stops once more than `max_states` states are discovered.
    `goal_test(lattice)` gives the test of an integer state."""
    lat = _lattice(cells, None if s0[:2] in cells else s0[:2])
    is_goal = goal_test(lat)
    start = 4 * lat.index[s0[:2]] + s0[2]
    parent, how = [-2] * len(lat.states), bytearray(len(lat.states))
    parent[start] = -1
    todo, discovered, ahead = deque([start]), 1, lat.ahead
    while todo and discovered <= max_states:
        s = todo.popleft()
        if is_goal(s):
            goal, moves = lat.states[s], []
            while parent[s] >= 0:
                moves.append(_ACTIONS[how[s]])
                s = parent[s]
            return goal, moves[::-1]
        base, r = s & ~3, s & 3
        for nxt, action in ((ahead[s], 0), (base | ((r - 1) & 3), 1), (base | ((r + 1) & 3), 2)):
            if nxt >= 0 and parent[nxt] == -2:
                parent[nxt], how[nxt] = s, action
                discovered += 1
                todo.append(nxt)
    return None


def nearest_goal(cells: frozenset[Cell], start: Pose, is_goal: Callable[[State], bool],
                 max_states: int = 20000) -> tuple[State, list[str]] | None:
    """Breadth-first search for the closest state satisfying `is_goal`: (state, moves) or None."""
    return _search(cells, state_of(start), lambda lat: lambda s: is_goal(lat.states[s]), max_states)


@lru_cache(maxsize=65536)
def path_to_cell(cells: frozenset[Cell], start: State, cell: Cell) -> tuple[State, tuple[str, ...]] | None:
    """nearest_goal from a lattice state to a cell (any heading), kept: exploration walks to the same
    waypoints from the same states again and again (every annotation of a trial starts at one pose); the
    search reads no horizon."""
    def at_cell(lat: _Lattice) -> Callable[[int], bool]:
        target = lat.index.get(cell, -1)
        return lambda s: s >> 2 == target

    found = _search(cells, start, at_cell, 20000)
    return None if found is None else (found[0], tuple(found[1]))


def horizon_towards(pose: Pose, camera_height: float, position: tuple[float, float, float]) -> int:
    """The lattice horizon that best centres a point vertically in view."""
    dh = math.hypot(position[0] - pose.x, position[2] - pose.z)
    down = math.degrees(math.atan2(camera_height - position[1], max(dh, 0.1)))
    return min(HORIZONS, key=lambda h: abs(h - down))


@lru_cache(maxsize=4096)
def exploration_waypoints(cells: frozenset[Cell], start: Cell, k: int) -> tuple[Cell, ...]:
    """Up to k cells that spread over the reachable area (greedy farthest-point order from `start`); kept,
    as every annotation of a trial explores from the same cells."""
    pool = sorted(cells)
    if not pool:
        return ()
    best = {c: abs(c[0] - start[0]) + abs(c[1] - start[1]) for c in pool}
    out: list[Cell] = []
    for _ in range(min(k, len(pool))):
        far = max(pool, key=lambda c: (best[c], c))
        if best[far] == 0:
            break
        out.append(far)
        for c in pool:
            best[c] = min(best[c], abs(c[0] - far[0]) + abs(c[1] - far[1]))
    return tuple(out)
