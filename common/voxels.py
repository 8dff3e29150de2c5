"""A voxel grid over a cloud: the mean point and the point count of each occupied voxel."""

from __future__ import annotations

import numpy as np


def voxel_means(points: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (K, 3) of the occupied voxels of edge `size` (metres) of `points` (N, 3), and
    how many points fell in each (K,) int. Perception downsamples with it, the planner's
    features weigh voxels by their counts."""
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    cells = np.floor(points / size).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.column_stack([np.bincount(inverse, weights=points[:, i]) for i in range(3)])
    return sums / counts[:, None], counts
