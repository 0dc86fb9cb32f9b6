"""The subgoal-level interface between a high-level controller and the symbolic world.

A policy sees the goal instruction, its own subgoal history and the map that the shared perfect-
perception observation model (alfred/observe.py) has built, and answers one `Subgoal` at a time:
an interaction type with an argument class and, optionally, a 3-D mask over the voxel grid. The
runner grounds it to an instance, navigates, interacts, and reports the outcome in the next
observation's history; a failed subgoal is simply dropped (the policy predicts again).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from alfredmat.alfred.geometry import Pose
from alfredmat.alfred.observe import ObservedMap
from alfredmat.alfred.vocab import STOP


@dataclass(frozen=True)
class Subgoal:
    """One high-level step.

    Attributes:
        action: an interaction of vocab.INTERACTIONS, or "Stop".
        object_class: the argument class (the receptacle's class for PutObject).
        mask: optional float weights over the flat voxel grid (61·61·10); grounding picks the observed
            instance of `object_class` whose voxel carries the most mass.
        object_id: an exact instance (the expert's); skips grounding.
        pose: an interaction pose to walk to (the expert's); else the world computes one.
        path: the exact low-level navigation steps to take first (the expert's own, for its replay);
            else the world plans them.
    """

    action: str
    object_class: str = ""
    mask: np.ndarray | None = None
    object_id: str | None = None
    pose: Pose | None = None
    path: tuple[str, ...] | None = None

    @property
    def is_stop(self) -> bool:
        """Whether this ends the episode."""
        return self.action == STOP


STOP_SUBGOAL = Subgoal(STOP)


@dataclass(frozen=True)
class Outcome:
    """What became of a subgoal: the instance it was grounded to, success, the failure reason, steps used."""

    subgoal: Subgoal
    object_id: str | None
    success: bool
    reason: str
    steps: int


@dataclass(frozen=True)
class EpisodeContext:
    """What a policy is told at reset: what an agent in AI2-THOR is given, the instruction. The episode's
    ids serve only to seed a sampling policy. Nothing of the plan, the task type or the scene's files is
    here: the expert, which replays the plan, is handed its trajectory when it is built."""

    task_id: str
    repeat_idx: int
    goal: str


@dataclass(frozen=True)
class Observation:
    """The policy's input at a subgoal boundary."""

    goal: str
    history: tuple[Outcome, ...]
    seen: ObservedMap | None  # None when the policy declared `observes = False`
    held_class: str
    pose: Pose


class Policy(Protocol):
    """A high-level controller. `observes` = False lets the runner skip building the observed map."""

    observes: bool

    def reset(self, ctx: EpisodeContext) -> None:
        """Start an episode."""

    def next_subgoal(self, obs: Observation) -> Subgoal:
        """The next subgoal, or STOP_SUBGOAL."""
