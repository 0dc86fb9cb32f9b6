"""Scene layout files of gen/layouts: reachable positions, static receptacles and their poses."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from alfredmat.alfred.geometry import Pose, VoxelGrid
from alfredmat.alfred.trajectory import TrajectoryError, load_json, parse_object_id


@dataclass(frozen=True)
class Layout:
    """One FloorPlan: reachable lattice, static receptacles with interaction poses, class list."""

    scene_num: int
    reachable: np.ndarray  # (M, 2) x, z on the 0.25 m lattice
    openable: dict[str, Pose]  # static receptacle objectId → the planner's interaction pose
    classes: tuple[str, ...]
    grid: VoxelGrid


@lru_cache(maxsize=256)
def load_layout(layouts_dir: str, scene_num: int) -> Layout:
    """Read FloorPlan<N>-{layout.npy, openable.json, objects.json}; TrajectoryError if unusable."""
    base = Path(layouts_dir) / f"FloorPlan{scene_num}"
    npy = Path(f"{base}-layout.npy")
    if not npy.exists():
        raise TrajectoryError(f"unknown scene {scene_num}: {npy.name} not in {layouts_dir}")
    try:
        reachable = np.load(npy, allow_pickle=False).astype(np.float64).reshape(-1, 2)
    except (ValueError, OSError) as e:
        raise TrajectoryError(f"scene {scene_num}: unreadable {npy.name}: {e}") from None
    if len(reachable) == 0 or not np.isfinite(reachable).all():
        raise TrajectoryError(f"scene {scene_num}: {npy.name} has no finite reachable positions")
    openable = _openable(Path(f"{base}-openable.json"))
    objects_file = Path(f"{base}-objects.json")
    classes = tuple(load_json(objects_file)) if objects_file.exists() else ()
    return Layout(scene_num, reachable, openable, classes, VoxelGrid.for_reachable(reachable))


def _openable(path: Path) -> dict[str, Pose]:
    if not path.exists():
        return {}
    raw = load_json(path)
    out = {}
    for oid, (x, z, rot, hor) in raw.items():
        parse_object_id(oid)
        out[oid] = Pose(float(x), float(z), int(rot) % 360, int(hor))
    return out
