"""One closed-loop episode: a public `step` that counts steps and failures and updates the agent's map.

The map is built here and nowhere else: evaluation drives a `Runner` through the subgoal loop
(sim/loop.py), preprocessing drives one through the expert's own low-level actions
(preprocess/samples.py), so a training map and a test map of the same moment are the same map.
With a noisy detector (`perception`, alfred/detector.py) every view passes through it into the map;
the world still judges every action against the true state.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from alfredmat.alfred.detector import NoisyDetector
from alfredmat.alfred.geometry import Pose, VoxelGrid, step_pose
from alfredmat.alfred.observe import FLOOR_Y_M, OPENING_SPIN, ObservedMap, visible
from alfredmat.alfred.perception import SURFACE_CLASSES
from alfredmat.alfred.vocab import INTERACTIONS, NAVIGATION_ACTIONS
from alfredmat.sim.actions import ReachRule, interact
from alfredmat.sim.reach import reach_failure
from alfredmat.sim.state import World, cell_of

MIN_HORIZON, MAX_HORIZON = -30, 60
# The failure that tells an agent nothing is where its map put the target (THOR's "no object at the
# interaction point"): only a false detection gets it, and under noisy perception it is dropped from the
# map. A misplaced real object fails by reach, as under the oracle, and its next view re-places it.
NOTHING_THERE = "no object "


@dataclass(frozen=True)
class Limits:
    """Episode bounds (ALFRED's 1000 steps and 10 failures) and the exploration budget.

    Attributes:
        max_steps: low-level steps before the episode ends (ALFRED: 1000).
        max_failures: failed actions before the episode ends (ALFRED: 10).
        max_subgoals: stop after this many subgoals (partial-plan states); None: no limit.
        explore_waypoints: waypoints the bounded exploration visits (spinning at each) while a subgoal's
            object class has not been seen.
        explore_steps: low-level steps one such exploration may take.
    """

    max_steps: int = 1000
    max_failures: int = 10
    max_subgoals: int | None = None
    explore_waypoints: int = 6
    explore_steps: int = 200

    def __post_init__(self) -> None:
        for name in ("max_steps", "max_failures", "explore_waypoints", "explore_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"Limits.{name} must be >= 0, got {getattr(self, name)}")
        if self.max_subgoals is not None and self.max_subgoals < 0:
            raise ValueError(f"Limits.max_subgoals must be >= 0 or None, got {self.max_subgoals}")


@dataclass
class Runner:
    """The world plus the counters of ALFRED's evaluation; `step` is the only way to act."""

    world: World
    grid: VoxelGrid
    limits: Limits = field(default_factory=Limits)
    observe: bool = True
    reach: ReachRule = reach_failure
    steps: int = 0
    failures: int = 0
    end_reason: str = ""
    seen: ObservedMap | None = None
    perception: NoisyDetector | None = None  # None: perfect perception (the oracle)
    # called after every counted step with (runner, action, target, failure reason): recording only
    # (alfredmat viz); it must not act, so the episode is the same with or without it
    observer: Callable[[Runner, str, str | None, str | None], None] | None = field(default=None, repr=False)
    _floor_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    _floor_flat: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    _visible_cache: tuple[list[str], np.ndarray, set[str]] | None = field(default=None, repr=False)
    # poses whose floor view is already in the map: seeing it again adds nothing (a set union)
    _floor_seen_from: set[Pose] = field(default_factory=set, repr=False)
    # under the oracle, the objects in view per pose since the last interaction (the same objects at the
    # same positions, so the same view): a walk revisits poses, and every spin turns on the spot
    _view_cache: dict[Pose, tuple[list[str], list[str], np.ndarray]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.observe:
            self.seen = ObservedMap(self.grid)
            cells = sorted(self.world.floor)
            xz = np.array(cells, dtype=np.float64).reshape(-1, 2) * 0.25
            self._floor_points = np.column_stack([xz[:, 0], np.full(len(xz), FLOOR_Y_M), xz[:, 1]])
            self._floor_flat = self.grid.flat_cells_2d(xz)
            self._look()

    @property
    def done(self) -> bool:
        """Whether a limit has ended the episode (sets `end_reason`)."""
        if self.steps >= self.limits.max_steps:
            self.end_reason = self.end_reason or "max_steps"
        elif self.failures >= self.limits.max_failures:
            self.end_reason = self.end_reason or "max_failures"
        return bool(self.end_reason)

    def step(self, action: str, target_id: str | None = None) -> str | None:
        """One low-level action (counted, failed ones too); returns the failure reason or None."""
        if self.done:
            return "episode is over"
        self.steps += 1
        why = self._apply(action, target_id)
        if why is not None:
            self.failures += 1
            if self.perception is not None and self.seen is not None and target_id in self.seen.seen \
                    and why.startswith(NOTHING_THERE):
                self.seen.forget(target_id)
                self.perception.stats["forgotten"] += 1
        elif self.observe:
            self._after(action, target_id)
        if self.observer is not None:
            self.observer(self, action, target_id, why)
        return why

    def fail(self, reason: str) -> str:
        """A subgoal that failed before any action (no instance, no path): counts as a failure."""
        self.failures += 1
        return reason

    def _apply(self, action: str, target_id: str | None) -> str | None:
        w = self.world
        if action in NAVIGATION_ACTIONS:
            nxt = step_pose(w.pose, action)
            if action == "MoveAhead_25" and cell_of(nxt.x, nxt.z) not in w.reachable:
                return "blocked"
            if not MIN_HORIZON <= nxt.horizon <= MAX_HORIZON:
                return "horizon limit"
            w.pose = nxt
            return None
        if action in INTERACTIONS:
            return interact(w, action, target_id or "", self.reach)
        return f"unknown action {action!r}"

    def _after(self, action: str, target_id: str | None) -> None:
        assert self.seen is not None
        if action in INTERACTIONS:
            self._visible_cache = None  # only interactions move, hide or reveal objects
            self._view_cache.clear()
        if action == "PickupObject" and self.world.held:
            self.seen.move(self.world.held, None)
        elif action == "SliceObject" and target_id:
            self.seen.move(target_id, None)  # the whole object is gone; its pieces are seen below
        self._look()

    def _look(self) -> None:
        """Record what the camera sees now (the shared observation model): objects and floor."""
        assert self.seen is not None
        w = self.world
        camera = w.camera()
        if len(self._floor_points) and w.pose not in self._floor_seen_from:
            self.seen.observe_floor(self._floor_flat[camera.in_view(self._floor_points)])
            self._floor_seen_from.add(w.pose)
        if self._visible_cache is None:
            ids = [oid for oid in w.objects if oid not in w.removed and not w.in_hand(oid)]
            pos = np.array([w.objects[i].position for i in ids]).reshape(-1, 3)
            self._visible_cache = (ids, pos, {i for i in ids if w.hidden(i)})
        ids, pos, hidden = self._visible_cache
        if not ids:
            return
        if self.perception is None and w.pose in self._view_cache:
            self.seen.observe(*self._view_cache[w.pose])
            return
        vis = visible(camera, ids, pos, hidden)
        idx = {oid: k for k, oid in enumerate(ids)}
        types, at = [w.objects[i].object_type for i in vis], pos[[idx[i] for i in vis]]
        if self.perception is None:
            self._view_cache[w.pose] = (vis, types, at)
            self.seen.observe(vis, types, at)
            return
        surfaces = at[[k for k, t in enumerate(types) if t in SURFACE_CLASSES]]
        view = (w.pose.x, w.pose.z, w.pose.rotation, w.pose.horizon)
        det = self.perception.detect(view, camera.centre, vis, types, at, surfaces)
        self.seen.observe(det.ids, det.labels, det.positions, det.bleed)

    def believed(self, oid: str) -> tuple[str, tuple[float, float, float]]:
        """The class and position the agent navigates by: its map's under noisy perception (a spurious
        or misplaced detection leads it astray), the world's under the oracle (where the map is right)."""
        if self.perception is not None and self.seen is not None and oid in self.seen.seen:
            t, p = self.seen.seen[oid]
            return t, (float(p[0]), float(p[1]), float(p[2]))
        o = self.world.objects[oid]
        return o.object_type, o.position

    def walk(self, actions: tuple[str, ...] | list[str]) -> bool:
        """Execute navigation steps until done; False when the episode ended or a step failed."""
        for a in actions:
            if self.done or self.step(a) is not None:
                return False
        return True

    def opening_spin(self) -> None:
        """HLSM's opening look-around: four left turns (every heading seen, back to the start heading),
        each a counted step. Every policy that observes starts with it, in training data too."""
        self.walk(OPENING_SPIN)

    def snapshot(self) -> MapSnapshot:
        """The agent's map now, in the shard columns' encoding."""
        assert self.seen is not None
        vox, cls = self.seen.voxels()
        w = self.world
        held = w.objects[w.held].object_type if w.held else ""
        return MapSnapshot(vox, cls, self.seen.floor_cells(), held)


@dataclass(frozen=True)
class MapSnapshot:
    """The map at one moment: object voxels with their class indices, observed floor cells, held class."""

    state_voxels: np.ndarray  # int32 flat voxel indices, sorted with their classes
    state_classes: np.ndarray  # int16 argument-class index per voxel
    state_floor: np.ndarray  # int32 flat 2-D cells ix·61 + iz
    held_class: str

    def to_json(self, subgoal_index: int) -> dict:
        """One line of observations/<task_id>_<repeat_idx>.jsonl (docs/contracts.md, "Observation export")."""
        return {"subgoal_index": subgoal_index, "state_voxels": self.state_voxels.tolist(),
                "state_classes": self.state_classes.tolist(), "state_floor": self.state_floor.tolist(),
                "held_class": self.held_class}
