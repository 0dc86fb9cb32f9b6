"""Recording one closed-loop episode for `alfredmat viz`: what the agent knew and did at every step.

The recorder only watches: it wraps the policy (to see each subgoal as it is issued) and is the
runner's step observer (to copy the pose, the observed map and the counters after each counted step).
Nothing it does reaches the world, so the episode's record equals the one `alfredmat eval` wrote; `check`
compares the two. Positions are stored in grid-cell units (x, z of the 61 × 61 map) for the renderer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from alfredmat.alfred.geometry import GRID_XZ, GRID_Y, VOXEL_M, VoxelGrid
from alfredmat.alfred.splits import AlfredRoot, Episode
from alfredmat.alfred.trajectory import Trajectory
from alfredmat.sim.episode import Runner
from alfredmat.sim.policy import Observation, Outcome, Policy, Subgoal

CHECKED_FIELDS = ("success", "completed_goal_conditions", "total_goal_conditions", "path_len", "failures",
                  "end_reason", "subgoals", "failed_subgoals")


class RecordingError(ValueError):
    """An episode that cannot be found, or a re-run that differs from the recorded one."""


@dataclass(frozen=True)
class StepFrame:
    """The state after one counted low-level step (cell units: x right, z up on the map)."""

    step: int
    action: str
    target: str | None
    failure: str | None
    failures: int
    agent: tuple[float, float, int]  # cell x, cell z, yaw (deg, 0 = +z)
    held: str
    floor_seen: np.ndarray  # flat 2-D cells ix·61 + iz
    objects: tuple[tuple[str, str, float, float], ...]  # observed: (object id, class, cell x, cell z)
    subgoal: int  # index of the subgoal being executed (-1: the opening spin)


@dataclass(frozen=True)
class IssuedSubgoal:
    """A subgoal as the policy issued it, with what became of it."""

    index: int
    action: str
    object_class: str
    mask_2d: np.ndarray | None  # (61, 61) the 3-D mask's maximum over heights
    issued_at: int  # runner.steps when issued
    object_id: str | None = None
    success: bool | None = None  # None: Stop, or never executed
    reason: str = ""
    target_cell: tuple[float, float] | None = None  # the grounded instance's cell at the end


@dataclass
class Recording:
    """Everything the renderer needs about one episode."""

    task_id: str
    repeat_idx: int
    goal: str
    floor_all: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # the floor plan's cells
    frames: list[StepFrame] = field(default_factory=list)
    subgoals: list[IssuedSubgoal] = field(default_factory=list)
    record: dict[str, Any] = field(default_factory=dict)  # the episodes.jsonl line


class _WatchedPolicy:
    """Passes every call through; notes each issued subgoal and the step count it was issued at."""

    def __init__(self, inner: Policy, recorder: Recorder) -> None:
        self.inner, self.recorder = inner, recorder
        self.observes = inner.observes

    def reset(self, ctx: Any) -> None:
        self.inner.reset(ctx)

    def next_subgoal(self, obs: Observation) -> Subgoal:
        sg = self.inner.next_subgoal(obs)
        self.recorder.issued(sg)
        return sg


class Recorder:
    """Attach to an episode (`evaluate_episode(..., recorder=)`), then read `recording`."""

    def __init__(self) -> None:
        self.recording: Recording | None = None
        self._runner: Runner | None = None
        self._grid: VoxelGrid | None = None
        self._raw: list[Subgoal] = []

    def attach(self, runner: Runner, policy: Policy, traj: Trajectory, goal: str) -> Policy:
        """Start recording this runner; returns the policy to drive it with (the same decisions)."""
        self._runner, self._grid = runner, runner.grid
        runner.observer = self._after_step
        cells = np.array(sorted(runner.world.floor), dtype=np.float64).reshape(-1, 2) * 0.25
        self.recording = Recording(traj.task_id, -1, goal, runner.grid.flat_cells_2d(cells))
        return _WatchedPolicy(policy, self)

    def _cell(self, x: float, z: float) -> tuple[float, float]:
        assert self._grid is not None
        return (x - self._grid.x0) / VOXEL_M, (z - self._grid.z0) / VOXEL_M

    def issued(self, sg: Subgoal) -> None:
        """The policy answered `sg` at the current step count."""
        assert self.recording is not None and self._runner is not None
        mask = None
        if sg.mask is not None:
            mask = np.asarray(sg.mask, dtype=np.float32).reshape(GRID_XZ, GRID_XZ, GRID_Y).max(axis=2)
        self._raw.append(sg)
        self.recording.subgoals.append(IssuedSubgoal(len(self.recording.subgoals), sg.action, sg.object_class,
                                                     mask, self._runner.steps))

    def _after_step(self, runner: Runner, action: str, target: str | None, why: str | None) -> None:
        assert self.recording is not None
        w = runner.world
        held = w.objects[w.held].object_type if w.held else ""
        seen = runner.seen.seen if runner.seen is not None else {}
        objects = tuple((oid, t, *self._cell(float(p[0]), float(p[2]))) for oid, (t, p) in seen.items())
        floor = runner.seen.floor_cells() if runner.seen is not None else np.zeros(0, np.int32)
        cx, cz = self._cell(w.pose.x, w.pose.z)
        self.recording.frames.append(StepFrame(runner.steps, action, target, why, runner.failures,
                                               (cx, cz, w.pose.rotation), held, floor, objects,
                                               len(self.recording.subgoals) - 1))

    def finish(self, outcomes: list[Outcome], record: dict[str, Any]) -> None:
        """The episode ended: join each executed subgoal with its outcome."""
        assert self.recording is not None and self._runner is not None
        rec = self.recording
        rec.repeat_idx, rec.record = int(record["repeat_idx"]), dict(record)
        w = self._runner.world
        for k, o in enumerate(outcomes):
            pos = w.objects[o.object_id].position if o.object_id in w.objects else None
            cell = self._cell(pos[0], pos[2]) if pos is not None else None
            s = rec.subgoals[k]
            rec.subgoals[k] = IssuedSubgoal(s.index, s.action, s.object_class, s.mask_2d, s.issued_at,
                                            o.object_id, o.success, o.reason, cell)
        self._runner.observer = None


def find_episode(ar: AlfredRoot, split: str, episode: str | None, index: int | None) -> Episode:
    """The episode named `TASK_ID[:REPEAT]` (trial id or task folder/trial id) or the split's N-th."""
    episodes = ar.episodes(split)
    if (episode is None) == (index is None):
        raise RecordingError("give exactly one of --episode TASK_ID[:REPEAT] and --index N")
    if index is not None:
        if not 0 <= index < len(episodes):
            raise RecordingError(f"--index {index}: {split} has {len(episodes)} episodes (0..{len(episodes) - 1})")
        return episodes[index]
    assert episode is not None
    task, _, rep = episode.partition(":")
    try:
        repeat = int(rep) if rep else 0
    except ValueError:
        raise RecordingError(f"--episode {episode!r}: REPEAT must be an integer") from None
    for e in episodes:
        if (e.task == task or e.task.rsplit("/", 1)[-1] == task) and e.repeat_idx == repeat:
            return e
    raise RecordingError(f"no episode {task}:{repeat} in {split} ({len(episodes)} episodes)")


def recorded_line(episodes_jsonl: Path, ep: Episode) -> dict[str, Any] | None:
    """The episode's line in an evaluation's episodes.jsonl, if it has one."""
    if not episodes_jsonl.is_file():
        return None
    for line in episodes_jsonl.read_bytes().splitlines():
        try:
            r = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            continue
        if r.get("task") == ep.task and r.get("repeat_idx") == ep.repeat_idx and "error" not in r:
            return r
    return None


def check(record: dict[str, Any], recorded: dict[str, Any]) -> None:
    """Raise RecordingError naming the first field where the re-run differs from the recorded episode."""
    for k in CHECKED_FIELDS:
        if k in recorded and record.get(k) != recorded[k]:
            raise RecordingError(f"the re-run differs from episodes.jsonl: {k} {record.get(k)!r} != {recorded[k]!r} "
                                 "(another checkpoint, world or code version?)")
