"""A voxel grid over a cloud: each point's voxel, and the mean point and the point count of each
occupied voxel."""

from __future__ import annotations

import numpy as np


def voxel_keys(points: np.ndarray, size: float) -> np.ndarray:
    """One int64 per point (N,), equal for the points of one voxel of edge `size` (metres), in
    the lexicographic order of the voxels' (x, y, z) indices: np.unique of the keys is that of
    the index rows, many times faster. `points` must not be empty."""
    return cell_keys(np.floor(points / size).astype(np.int64))


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """One int64 per integer cell (N, D), in the lexicographic order of the rows (voxel_keys):
    each row's flat index in the grid that just holds them all. `cells` must not be empty."""
    low = cells.min(axis=0)
    span = cells.max(axis=0) - low + 1
    keys: np.ndarray = np.ravel_multi_index(tuple((cells - low).T), tuple(span))
    return keys.astype(np.int64)


def voxel_means(points: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (K, 3) of the occupied voxels of edge `size` (metres) of `points` (N, 3), and
    how many points fell in each (K,) int. Perception downsamples with it, the planner's
    features weigh voxels by their counts."""
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    keys = voxel_keys(points, size)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.column_stack([np.bincount(inverse, weights=points[:, i]) for i in range(3)])
    return sums / counts[:, None], counts
