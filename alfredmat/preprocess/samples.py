"""One trajectory → its table rows: the trajectory, its annotations, and one row per subgoal.

The expert's path is replayed by dead reckoning; along it, the shared observation model records
what a perfect-perception agent would have seen (`alfredmat.alfred.observe`). Each interaction
becomes a subgoal sample labelled with its type, argument class and 3-D argument mask (the 2-D
interaction mask lifted at the target's depth), with the state at the start of the navigation
that precedes it. Objects the expert moves are tracked to where it put them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from alfredmat.alfred.geometry import Camera, Pose, dead_reckon
from alfredmat.alfred.layout import Layout
from alfredmat.alfred.masks import lift_mask, rle_pixels
from alfredmat.alfred.observe import ObservedMap, look_around, visible
from alfredmat.alfred.scene import Scene, build_scene, hidden_ids
from alfredmat.alfred.trajectory import LowAction, Trajectory, parse_object_id
from alfredmat.alfred.vocab import INTERACTIONS, STOP


@dataclass
class _Tracker:
    """Where every object is as the expert acts, and what the agent has seen."""

    scene: Scene
    height: float
    seen: ObservedMap
    positions: dict[str, np.ndarray] = field(default_factory=dict)
    parents: dict[str, str | None] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    opened: set[str] = field(default_factory=set)
    held: str | None = None
    _cache: tuple[list[str], np.ndarray, set[str]] | None = None

    @classmethod
    def start(cls, scene: Scene, height: float) -> _Tracker:
        t = cls(scene, height, ObservedMap(scene.layout.grid))
        for oid, o in scene.objects.items():
            t.positions[oid], t.parents[oid], t.types[oid] = o.position.copy(), o.parent, o.object_type
        return t

    def look(self, pose: Pose) -> None:
        if self._cache is None:  # positions only change when the expert interacts
            ids = [k for k in self.positions if k != self.held]
            pos = np.stack([self.positions[k] for k in ids]) if ids else np.zeros((0, 3))
            self._cache = (ids, pos, hidden_ids(self.scene, self.opened, self.parents))
        ids, pos, hid = self._cache
        vis = set(visible(Camera(pose, self.height), ids, pos, hid))
        vids = [k for k in ids if k in vis]
        self.seen.observe(vids, [self.types[k] for k in vids], [self.positions[k] for k in vids])

    def ensure(self, object_id: str) -> None:
        """Make sure an id the plan names exists (e.g. a receptacle only the plan mentions)."""
        if object_id not in self.positions:
            ref = parse_object_id(object_id)
            self.positions[object_id] = np.array(ref.position)
            self.parents[object_id], self.types[object_id] = None, ref.object_type
            self._cache = None

    def apply(self, la: LowAction, camera: Camera, future_ids: list[str]) -> None:
        """The interaction's effect on positions, containment, openness and the hand."""
        self._cache = None
        if la.action == "PickupObject":
            self.held = la.object_id
            self.parents[la.object_id] = None
            self.seen.move(la.object_id, None)
        elif la.action == "PutObject" and self.held is not None:
            rid = la.receptacle_id
            spot = _put_spot(la, camera, self.positions[rid])
            self.positions[self.held], self.parents[self.held] = spot, rid
            self.seen.observe([self.held], [self.types[self.held]], [spot])
            self.held = None
        elif la.action == "OpenObject":
            self.opened.add(la.object_id)
        elif la.action == "CloseObject":
            self.opened.discard(la.object_id)
        elif la.action == "SliceObject":
            self._slice(la.object_id, future_ids)

    def _slice(self, oid: str, future_ids: list[str]) -> None:
        base = self.positions.pop(oid)
        parent = self.parents.pop(oid, None)
        self.seen.move(oid, None)
        self.types.pop(oid, None)
        pieces = sorted({f for f in future_ids if f.startswith(oid + "|")})
        for pid in pieces:
            self.positions[pid], self.parents[pid] = base.copy(), parent
            self.types[pid] = parse_object_id(pid).object_type


def _put_spot(la: LowAction, camera: Camera, receptacle_pos: np.ndarray) -> np.ndarray:
    """Where a put object lands: the mask's median pixel cast to the receptacle's depth."""
    rows, cols = rle_pixels(la.mask or [])
    depth = float(camera.to_camera(receptacle_pos[None])[0, 2])
    if rows.size == 0 or depth <= 0:
        return receptacle_pos.copy()
    return camera.unproject(np.array([np.median(rows)]), np.array([np.median(cols)]), depth)[0]


def _target_depth(camera: Camera, position: np.ndarray) -> float:
    return max(float(camera.to_camera(position[None])[0, 2]), 0.05)


def trajectory_row(traj: Trajectory, split: str, layout: Layout | None) -> dict:
    """The trajectories-table row."""
    p = traj.pddl
    return {
        "task_id": traj.task_id, "split": split, "task_type": traj.task_type, "scene_num": traj.scene_num,
        "object_target": p.object_target if p else "", "object_sliced": bool(p.object_sliced) if p else False,
        "parent_target": p.parent_target if p else "", "mrecep_target": p.mrecep_target if p else "",
        "toggle_target": p.toggle_target if p else "", "expert_low_actions": len(traj.low),
        "grid_origin_x": float(layout.grid.x0) if layout else float("nan"),
        "grid_origin_z": float(layout.grid.z0) if layout else float("nan"),
    }


def subgoal_rows(traj: Trajectory, layout: Layout) -> list[dict]:
    """One row per interaction, then Stop, in plan order."""
    scene = build_scene(traj, layout)
    tracker = _Tracker.start(scene, traj.camera_height)
    for ref in (la.target_id for la in traj.low if la.target_id):
        tracker.ensure(ref)
    poses = dead_reckon(traj.init_pose, [la.action for la in traj.low])
    for p in look_around(traj.init_pose):
        tracker.look(p)
    all_ids = [i for la in traj.low for i in (la.object_id, la.receptacle_id) if i]
    rows, state = [], _snapshot(tracker)
    for i, la in enumerate(traj.low):
        if la.action not in INTERACTIONS:
            tracker.look(poses[i + 1])
            continue
        tracker.ensure(la.target_id)
        camera = Camera(poses[i], traj.camera_height)
        target = tracker.positions[la.target_id]
        mask = lift_mask(la.mask or [], camera, _target_depth(camera, target), layout.grid)
        rows.append(_row(traj, len(rows), la.action, la.target_id, i, poses[i], mask, state))
        tracker.apply(la, camera, all_ids)
        tracker.look(poses[i + 1])
        state = _snapshot(tracker)
    rows.append(_row(traj, len(rows), STOP, "", -1, poses[-1], np.zeros(0, np.int32), state))
    return rows


def _snapshot(tracker: _Tracker) -> tuple[np.ndarray, np.ndarray, str]:
    vox, cls = tracker.seen.voxels()
    held = tracker.types.get(tracker.held, "") if tracker.held else ""
    return vox, cls, held


def _row(traj: Trajectory, k: int, action: str, target_id: str, low_idx: int, pose: Pose,
         mask: np.ndarray, state: tuple[np.ndarray, np.ndarray, str]) -> dict:
    vox, cls, held = state
    return {
        "task_id": traj.task_id, "subgoal_index": k, "action": action,
        "argument_class": parse_object_id(target_id).object_type if target_id else "",
        "argument_object_id": target_id, "low_idx": low_idx,
        "pose_x": float(pose.x), "pose_z": float(pose.z), "pose_rotation": int(pose.rotation),
        "pose_horizon": int(pose.horizon), "mask_voxels": mask.astype(np.int32),
        "state_voxels": vox, "state_classes": cls, "held_class": held,
    }
