"""The expert: replays a trajectory's own interaction sequence, with its exact instances.

Each interaction of plan.low_actions becomes one subgoal. With `nav="expert"` the subgoal carries the
expert's dead-reckoned pose at that action, so the world's A* walks there (its path length, not the
planner's, is what PLW weighs); with `nav="computed"` the world picks the interaction pose itself, as
it will for a trained model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from alfredmat.alfred.geometry import dead_reckon
from alfredmat.alfred.trajectory import Trajectory, parse_object_id
from alfredmat.alfred.vocab import INTERACTIONS
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Observation, Subgoal

EXPERT_NAV = ("expert", "computed")


def expert_subgoals(traj: Trajectory, nav: str = "expert") -> list[Subgoal]:
    """The plan's interactions as subgoals (target instance, and the expert's pose when nav="expert")."""
    if nav not in EXPERT_NAV:
        raise ValueError(f"nav must be one of {EXPERT_NAV}, got {nav!r}")
    assert traj.init_pose is not None
    poses = dead_reckon(traj.init_pose, [la.action for la in traj.low])
    out = []
    for i, la in enumerate(traj.low):
        if la.action not in INTERACTIONS or la.target_id is None:
            continue
        cls = parse_object_id(la.target_id).object_type
        out.append(Subgoal(la.action, cls, object_id=la.target_id, pose=poses[i] if nav == "expert" else None))
    return out


def expert_cells(traj: Trajectory) -> frozenset[tuple[int, int]]:
    """Lattice cells the expert stood on: reachable by construction (gen/layouts misses some, §3)."""
    assert traj.init_pose is not None
    poses = dead_reckon(traj.init_pose, [la.action for la in traj.low])
    return frozenset((round(p.x / 0.25), round(p.z / 0.25)) for p in poses)


@dataclass
class ExpertPolicy:
    """Replays the plan's interactions in order, then stops; failures do not change the script."""

    nav: str = "expert"
    observes: bool = False
    _queue: list[Subgoal] = field(default_factory=list)

    def reset(self, ctx: EpisodeContext) -> None:
        """Load the episode's plan."""
        self._queue = expert_subgoals(ctx.traj, self.nav)[::-1]

    def next_subgoal(self, obs: Observation) -> Subgoal:
        """The next scripted interaction, or Stop."""
        return self._queue.pop() if self._queue else STOP_SUBGOAL
