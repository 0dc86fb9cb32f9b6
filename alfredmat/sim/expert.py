"""The expert: replays a trajectory's own interaction sequence, with its exact instances.

Each interaction of plan.low_actions becomes one subgoal. With `nav="replay"` the subgoal carries the
expert's own low-level navigation steps before it (the agent walks exactly the path preprocessing
observed); with `nav="expert"` it carries the expert's dead-reckoned pose at that action, so the
world's A* walks there (its path length, not the planner's, is what PLW weighs); with `nav="computed"`
the world picks the interaction pose itself, as it will for a trained model. The plan's objectIds are
mapped to the world's ids (`resolve_id`) when the episode starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from alfredmat.alfred.geometry import dead_reckon
from alfredmat.alfred.scene import resolve_id
from alfredmat.alfred.trajectory import Trajectory, parse_object_id
from alfredmat.alfred.vocab import INTERACTIONS
from alfredmat.sim.nav import EXPERT_NAV, ExpertNav  # noqa: F401 (re-exported)
from alfredmat.sim.policy import STOP_SUBGOAL, EpisodeContext, Observation, Subgoal


def expert_subgoals(traj: Trajectory, nav: str = "expert", objects: Mapping[str, Any] | None = None) -> list[Subgoal]:
    """The plan's interactions as subgoals: the target instance (mapped into `objects`, the world's, when
    given), with the expert's pose (nav="expert") or its own steps since the last interaction ("replay")."""
    if nav not in EXPERT_NAV:
        raise ValueError(f"nav must be one of {EXPERT_NAV}, got {nav!r}")
    assert traj.init_pose is not None
    poses = dead_reckon(traj.init_pose, [la.action for la in traj.low])
    out, steps = [], []
    for i, la in enumerate(traj.low):
        if la.action not in INTERACTIONS:
            steps.append(la.action)
            continue
        if la.target_id is None:
            continue
        cls = parse_object_id(la.target_id).object_type
        oid = la.target_id if objects is None else (resolve_id(objects, la.target_id) or la.target_id)
        out.append(Subgoal(la.action, cls, object_id=oid, pose=poses[i] if nav == "expert" else None,
                           path=tuple(steps) if nav == "replay" else None))
        steps = []
    return out


@dataclass
class ExpertPolicy:
    """Replays the plan's interactions of `traj` in order, then stops; failures do not change the script.

    The only policy that reads a plan: it is given its trajectory, never through the episode context.
    `objects` (the world's objects) maps the plan's ids to the world's. It observes like every policy
    (opening spin included), so its path lengths and maps are those of any agent."""

    traj: Trajectory
    nav: str = "expert"
    observes: bool = True
    objects: Mapping[str, Any] | None = None
    _queue: list[Subgoal] = field(default_factory=list)

    def reset(self, ctx: EpisodeContext) -> None:
        """Load the plan."""
        self._queue = expert_subgoals(self.traj, self.nav, self.objects)[::-1]

    def next_subgoal(self, obs: Observation) -> Subgoal:
        """The next scripted interaction, or Stop."""
        return self._queue.pop() if self._queue else STOP_SUBGOAL
