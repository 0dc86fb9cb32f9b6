"""Shortest action sequences between poses on the reachable lattice (breadth-first search).

The expert walks with the same five actions as ALFRED's: a move is allowed only onto a reachable
lattice point, so every intermediate pose of a generated trajectory lies on `-layout.npy`.
"""

from __future__ import annotations

from collections import deque

from alfredmat.alfred.geometry import STEP_M, Pose

Cell = tuple[int, int, int]  # lattice i, lattice j, quarter turns
_AHEAD = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}


def _cell(pose: Pose) -> Cell:
    return round(pose.x / STEP_M), round(pose.z / STEP_M), (pose.rotation // 90) % 4


def _neighbours(c: Cell, reachable: frozenset[tuple[int, int]]) -> list[tuple[str, Cell]]:
    i, j, r = c
    out = []
    di, dj = _AHEAD[r]
    if (i + di, j + dj) in reachable:
        out.append(("MoveAhead_25", (i + di, j + dj, r)))
    out.append(("RotateLeft_90", (i, j, (r - 1) % 4)))
    out.append(("RotateRight_90", (i, j, (r + 1) % 4)))
    return out


def plan_path(start: Pose, goal: Pose, reachable: frozenset[tuple[int, int]]) -> list[str]:
    """Navigation actions from `start` to `goal` (position, rotation, then horizon); raises if unreachable."""
    src, dst = _cell(start), _cell(goal)
    prev: dict[Cell, tuple[Cell, str] | None] = {src: None}
    queue = deque([src])
    while queue and dst not in prev:
        c = queue.popleft()
        for action, n in _neighbours(c, reachable):
            if n not in prev:
                prev[n] = (c, action)
                queue.append(n)
    if dst not in prev:
        raise ValueError(f"no path from {start} to {goal}")
    actions: list[str] = []
    c = dst
    while prev[c] is not None:
        c, a = prev[c]  # type: ignore[misc]
        actions.append(a)
    actions.reverse()
    dh = goal.horizon - start.horizon
    actions += ["LookDown_15" if dh > 0 else "LookUp_15"] * (abs(dh) // 15)
    return actions
