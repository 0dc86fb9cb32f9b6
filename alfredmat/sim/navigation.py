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


def nearest_goal(cells: frozenset[Cell], start: Pose, is_goal: Callable[[State], bool],
                 max_states: int = 20000) -> tuple[State, list[str]] | None:
    """Breadth-first search for the closest state satisfying `is_goal`: (state, moves) or None."""
    s0 = state_of(start)
    came: dict[State, tuple[State, str] | None] = {s0: None}
    todo = deque([s0])
    while todo and len(came) <= max_states:
        s = todo.popleft()
        if is_goal(s):
            return s, _unwind(came, s)
        for action, n in _neighbours(cells, s):
            if n not in came:
                came[n] = (s, action)
                todo.append(n)
    return None


@lru_cache(maxsize=65536)
def path_to_cell(cells: frozenset[Cell], start: State, cell: Cell) -> tuple[State, tuple[str, ...]] | None:
    """nearest_goal from a lattice state to a cell (any heading), kept: exploration walks to the same
    waypoints from the same states again and again (every annotation of a trial starts at one pose); the
    search reads no horizon."""
    found = nearest_goal(cells, pose_of(start, 0), lambda s: s[:2] == cell)
    return None if found is None else (found[0], tuple(found[1]))


def horizon_towards(pose: Pose, camera_height: float, position: tuple[float, float, float]) -> int:
    """The lattice horizon that best centres a point vertically in view."""
    dh = math.hypot(position[0] - pose.x, position[2] - pose.z)
    down = math.degrees(math.atan2(camera_height - position[1], max(dh, 0.1)))
    return min(HORIZONS, key=lambda h: abs(h - down))


def exploration_waypoints(cells: frozenset[Cell], start: Cell, k: int) -> list[Cell]:
    """Up to k cells that spread over the reachable area (greedy farthest-point order from `start`)."""
    pool = sorted(cells)
    if not pool:
        return []
    best = {c: abs(c[0] - start[0]) + abs(c[1] - start[1]) for c in pool}
    out: list[Cell] = []
    for _ in range(min(k, len(pool))):
        far = max(pool, key=lambda c: (best[c], c))
        if best[far] == 0:
            break
        out.append(far)
        for c in pool:
            best[c] = min(best[c], abs(c[0] - far[0]) + abs(c[1] - far[1]))
    return out
