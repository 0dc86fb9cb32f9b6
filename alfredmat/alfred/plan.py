"""Plan structure: which low actions belong to which high-level step, and where each Goto ends."""

from __future__ import annotations

from dataclasses import dataclass

from alfredmat.alfred.geometry import dead_reckon
from alfredmat.alfred.trajectory import Trajectory


@dataclass(frozen=True)
class GotoCheck:
    """A GotoLocation's dead-reckoned end pose against its `loc`, both in loc units."""

    high_idx: int
    reckoned: tuple[int, int, int, int]
    expected: tuple[int, int, int, int]

    @property
    def ok(self) -> bool:
        """Whether the replay ends where the planner says."""
        return self.reckoned == self.expected


def goto_checks(traj: Trajectory) -> list[GotoCheck]:
    """One check per GotoLocation that has low actions."""
    poses = dead_reckon(traj.init_pose, [la.action for la in traj.low])
    last: dict[int, int] = {}
    for i, la in enumerate(traj.low):
        last[la.high_idx] = i
    out = []
    for h in traj.high:
        if h.loc is not None and h.high_idx in last:
            out.append(GotoCheck(h.high_idx, poses[last[h.high_idx] + 1].as_loc(), h.loc))
    return out
