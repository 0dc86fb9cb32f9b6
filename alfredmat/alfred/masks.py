"""ALFRED's run-length interaction masks, and their lifting into the voxel grid.

A mask is a list of [start, length] runs over the 1-pixels of a row-major 300×300 image; runs may
wrap across rows. Decoding is vectorised: one cumulative sum over run boundaries.
"""

from __future__ import annotations

import numpy as np

from alfredmat.alfred.geometry import IMAGE_SIZE, Camera, VoxelGrid

PIXELS = IMAGE_SIZE * IMAGE_SIZE


class MaskError(ValueError):
    """A mask whose runs are malformed or fall outside the 300×300 image."""


def check_rle(runs: list) -> np.ndarray:
    """Validate runs without decoding them; returns them as an (N, 2) int array."""
    try:
        arr = np.asarray(runs, dtype=np.int64).reshape(-1, 2) if len(runs) else np.zeros((0, 2), np.int64)
    except (ValueError, TypeError):
        raise MaskError("mask is not a list of [start, length] runs") from None
    starts, lengths = arr[:, 0], arr[:, 1]
    if (starts < 0).any() or (lengths < 0).any() or (starts + lengths > PIXELS).any():
        raise MaskError("mask run outside the 300x300 image")
    return arr


def decode_rle(runs: list) -> np.ndarray:
    """Runs [[start, length], ...] → a boolean (300, 300) image."""
    arr = check_rle(runs)
    starts, lengths = arr[:, 0], arr[:, 1]
    edges = np.zeros(PIXELS + 1, dtype=np.int32)
    np.add.at(edges, starts, 1)
    np.add.at(edges, starts + lengths, -1)
    return (np.cumsum(edges[:-1]) > 0).reshape(IMAGE_SIZE, IMAGE_SIZE)


def rle_pixels(runs: list) -> tuple[np.ndarray, np.ndarray]:
    """Runs → (rows, cols) of the 1-pixels, without materialising the image."""
    arr = check_rle(runs)
    lengths = arr[:, 1]
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    run_of = np.repeat(np.arange(len(arr)), lengths)
    offset = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    flat = arr[run_of, 0] + offset
    return flat // IMAGE_SIZE, flat % IMAGE_SIZE


def encode_rle(mask: np.ndarray) -> list[list[int]]:
    """A boolean image → ALFRED runs over its 1-pixels (the inverse of `decode_rle`)."""
    flat = np.asarray(mask, dtype=bool).reshape(-1).astype(np.int8)
    diff = np.diff(np.concatenate([[0], flat, [0]]))
    starts = np.flatnonzero(diff == 1)
    ends = np.flatnonzero(diff == -1)
    return [[int(s), int(e - s)] for s, e in zip(starts, ends)]


def lift_mask(runs: list, camera: Camera, depth: float, grid: VoxelGrid) -> np.ndarray:
    """The voxels (sorted flat indices) that an RLE mask covers at a given view-axis depth.

    Every mask pixel is cast to the plane at `depth` (the target's depth), which is the 3-D mask an
    agent with ground-truth depth would build for a thin object; pixels are visited on a 2-px
    lattice plus the mask's own pixels when it is small, which bounds the cost on large masks.
    """
    rows, cols = rle_pixels(runs)
    if rows.size == 0:
        return np.zeros(0, dtype=np.int32)
    if rows.size > 400:
        keep = (rows % 2 == 0) & (cols % 2 == 0)
        if keep.any():
            rows, cols = rows[keep], cols[keep]
    pts = camera.unproject(rows, cols, depth)
    flat = grid.flat(pts)
    return np.unique(flat[flat >= 0]).astype(np.int32)
