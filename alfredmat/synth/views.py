"""What the agent sees at a pose: view checks with a margin, horizon choice, and interaction masks.

Masks are discs around the target's projection, sized by the object's extent over its depth, so the
projected objectId position always lies on the mask (what HLSM-style lifting relies on).
"""

from __future__ import annotations

import numpy as np

from alfredmat.alfred.geometry import FOCAL_PX, IMAGE_SIZE, Camera, Pose
from alfredmat.alfred.masks import encode_rle
from alfredmat.synth.spec import AGENT_Y

CAMERA_Y = AGENT_Y + 0.675
MARGIN_PX = 12.0
HORIZONS: tuple[int, ...] = (30, 45, 15, 60, 0, -15, -30)  # preference order
REACH_M = 1.5  # THOR's interaction distance, judged horizontally
MAX_BEARING_DEG = 28.0  # half the 60° field of view, less a margin
_ROWS, _COLS = np.mgrid[0:IMAGE_SIZE, 0:IMAGE_SIZE]


def camera(pose: Pose) -> Camera:
    """The THOR camera of an agent standing at `pose`."""
    return Camera(pose, CAMERA_Y)


def visible(pose: Pose, points: np.ndarray, margin: float = MARGIN_PX) -> np.ndarray:
    """Which points project inside the image (with a margin), in front and within reach."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    uv, depth = camera(pose).project(pts)
    inside = ((uv >= margin) & (uv <= IMAGE_SIZE - 1 - margin)).all(1)
    dx, dz = pts[:, 0] - pose.x, pts[:, 2] - pose.z
    bearing = (np.degrees(np.arctan2(dx, dz)) - pose.rotation + 180.0) % 360.0 - 180.0
    # A pitched camera sees past ±30° of horizontal bearing near its feet; rules that judge view on the
    # bearing alone (the symbolic world's) would call such objects out of view, so keep inside it.
    return inside & (depth > 0.2) & (np.hypot(dx, dz) <= REACH_M - 0.25) & (np.abs(bearing) <= MAX_BEARING_DEG)


def best_horizon(x: float, z: float, rot: int, must: np.ndarray, slots: np.ndarray) -> tuple[int, np.ndarray]:
    """The horizon that shows every `must` point and the most slots; (horizon, slot mask) or (-999, _)."""
    best, best_mask = -999, np.zeros(len(slots), dtype=bool)
    for h in HORIZONS:
        pose = Pose(x, z, rot, h)
        if not visible(pose, must).all():
            continue
        mask = visible(pose, slots) if len(slots) else np.zeros(0, dtype=bool)
        if best == -999 or mask.sum() > best_mask.sum():
            best, best_mask = h, mask
    return best, best_mask


def render_mask(pose: Pose, position: np.ndarray, size: float) -> dict:
    """`discrete_action.args` of an interaction: a disc mask around the target, its bbox and point."""
    uv, depth = camera(pose).project(np.asarray(position, dtype=np.float64).reshape(1, 3))
    u, v = float(uv[0, 0]), float(uv[0, 1])
    radius = float(np.clip(FOCAL_PX * size / max(float(depth[0]), 0.1), 3.0, 120.0))
    mask = (_ROWS + 0.5 - v) ** 2 + (_COLS + 0.5 - u) ** 2 <= radius**2
    col, row = int(np.clip(np.floor(u), 0, IMAGE_SIZE - 1)), int(np.clip(np.floor(v), 0, IMAGE_SIZE - 1))
    mask[row, col] = True
    r_idx, c_idx = np.nonzero(mask)
    bbox = [int(c_idx.min()), int(r_idx.min()) + 1, int(c_idx.max()), int(r_idx.max()) + 1]
    return {"bbox": bbox, "mask": encode_rle(mask), "point": [col, row]}
