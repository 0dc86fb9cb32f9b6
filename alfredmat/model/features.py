"""Dense model inputs from sparse voxel lists (pure numpy, shared by training and inference).

The shards store each state as flat voxel indices `(ix*61 + iz)*10 + iy` with a class per voxel; the
model wants a few fixed-size arrays instead: a per-class "seen anywhere" vector, a held-object
multi-hot, bird's-eye-view (BEV) channels for the mask head and a normalised 2-D mask target. Every
builder here is one vectorised scatter, so a 20-step episode takes well under a millisecond per step.
"""

from __future__ import annotations

import numpy as np

from alfredmat.alfred.geometry import GRID_XZ, GRID_Y
from alfredmat.alfred.vocab import AFFORDANCE_GROUPS, ARGUMENT_CLASSES, NUM_CLASSES
from alfredmat.model.config import (  # noqa: F401 (the channel layout, numpy-free there; re-exported)
    AFFORDANCE_CHANNELS,
    NUM_AFFORDANCE,
    NUM_BEV_CHANNELS,
    NUM_TYPES,
    PAST_OFFSET,
    PROPOSAL_OFFSET,
)

GRID_X = GRID_XZ  # the voxel grid (docs/contracts.md), defined once in the domain layer
GRID_Z = GRID_XZ
NUM_CELLS = GRID_X * GRID_Z


def _group_table() -> np.ndarray:
    """(NUM_CLASSES, 4) bool: which class belongs to which affordance group, in channel order."""
    table = np.zeros((NUM_CLASSES, len(AFFORDANCE_GROUPS)), dtype=bool)
    for g, name in enumerate(("pickable", "receptacle", "togglable", "openable")):
        members = AFFORDANCE_GROUPS[name]
        for c, cls in enumerate(ARGUMENT_CLASSES):
            table[c, g] = cls in members
    return table


GROUP_TABLE = _group_table()


def voxel_cells(voxels: np.ndarray) -> np.ndarray:
    """Flat 2-D cell index `ix*61 + iz` of each flat voxel index (max over height = drop iy)."""
    return np.asarray(voxels, dtype=np.int64) // GRID_Y


def cell_map(cells: np.ndarray) -> np.ndarray:
    """(NUM_CELLS,) bool map with the given flat cells set."""
    out = np.zeros(NUM_CELLS, dtype=bool)
    out[np.asarray(cells, dtype=np.int64)] = True
    return out


def affordance_maps(state_voxels: np.ndarray, state_classes: np.ndarray,
                    floor_cells: np.ndarray) -> np.ndarray:
    """(7, NUM_CELLS) bool affordance maps in AFFORDANCE_CHANNELS order.

    Observed = any voxel seen in the column; obstacle = a voxel at height level >= 1; the four class
    groups come from GROUP_TABLE; ground = the floor cells the agent has seen.
    """
    voxels = np.asarray(state_voxels, dtype=np.int64)
    classes = np.asarray(state_classes, dtype=np.int64)
    cells = voxels // GRID_Y
    maps = np.zeros((NUM_AFFORDANCE, NUM_CELLS), dtype=bool)
    maps[0, cells] = True
    maps[1, cells[voxels % GRID_Y >= 1]] = True
    groups = GROUP_TABLE[classes]  # (V, 4)
    g_idx, v_idx = np.nonzero(groups.T)
    maps[2 + g_idx, cells[v_idx]] = True
    maps[6, np.asarray(floor_cells, dtype=np.int64)] = True
    return maps


def class_occupancy(state_voxels: np.ndarray, state_classes: np.ndarray, cls: int) -> np.ndarray:
    """Flat voxel indices of the state voxels whose class is `cls` (the 3-D occupancy of a class)."""
    return np.asarray(state_voxels, dtype=np.int64)[np.asarray(state_classes) == cls]


def state_vector(state_classes: np.ndarray, held_class: int) -> np.ndarray:
    """(2*NUM_CLASSES,) float32: classes seen anywhere (global max-pool of V_t) ‖ held multi-hot."""
    vec = np.zeros(2 * NUM_CLASSES, dtype=np.float32)
    vec[np.asarray(state_classes, dtype=np.int64)] = 1.0
    if held_class > 0:
        vec[NUM_CLASSES + held_class] = 1.0
    return vec


def mask_target(mask_voxels: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, float]:
    """Normalised 2-D target of a 3-D mask: max over height, restricted to observed cells.

    Returns the (NUM_CELLS,) float32 distribution and a weight of 1, or zeros and weight 0 when the
    mask is empty (Stop). When no mask cell is observed, the unrestricted mask is used instead, so a
    label is never silently dropped.
    """
    cells = cell_map(voxel_cells(mask_voxels))
    if not cells.any():
        return np.zeros(NUM_CELLS, dtype=np.float32), 0.0
    restricted = cells & observed
    if restricted.any():
        cells = restricted
    target = cells.astype(np.float32)
    return target / target.sum(), 1.0


def step_bev(state_voxels: np.ndarray, state_classes: np.ndarray, floor_cells: np.ndarray,
             past_masks: np.ndarray, subgoal_type: int | None, argument: int | None) -> np.ndarray:
    """(NUM_BEV_CHANNELS, NUM_CELLS) bool BEV input of the mask head for one subgoal step.

    `past_masks` is the (NUM_TYPES, NUM_CELLS) union of the earlier subgoals' masks of this episode by
    type. The proposal channel of `subgoal_type` holds the 2-D occupancy of `argument` (none when either
    is None, e.g. before the action predictor has chosen them at inference).
    """
    bev = np.zeros((NUM_BEV_CHANNELS, NUM_CELLS), dtype=bool)
    bev[:NUM_AFFORDANCE] = affordance_maps(state_voxels, state_classes, floor_cells)
    bev[PAST_OFFSET:PROPOSAL_OFFSET] = past_masks
    if subgoal_type is not None and argument:
        occupied = voxel_cells(class_occupancy(state_voxels, state_classes, argument))
        bev[PROPOSAL_OFFSET + subgoal_type, occupied] = True
    return bev
