"""Cloud fusion steps: workspace crop, outlier removal, the table plane tracked from frame to
frame (its fit: common.table_plane; voxels: common.voxels)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from stair_grasp.common.table_plane import NoPlaneError, fit_table_plane, refine_plane
from stair_grasp.perception.errors import PerceptionError


def inside(points: np.ndarray, lower: tuple[float, ...], upper: tuple[float, ...]) -> np.ndarray:
    """Which points (..., 3) lie inside the axis-aligned box [lower, upper]."""
    mask: np.ndarray = np.all((points >= np.asarray(lower)) & (points <= np.asarray(upper)), -1)
    return mask


def crop(points: np.ndarray, lower: tuple[float, ...], upper: tuple[float, ...]) -> np.ndarray:
    """The points inside the axis-aligned box [lower, upper]."""
    kept: np.ndarray = points[inside(points, lower, upper)]
    return kept


def remove_outliers(
    points: np.ndarray, neighbours: int, std_ratio: float, radius: float = np.inf
) -> np.ndarray:
    """Statistical outlier removal: drop points whose mean distance to their `neighbours`
    nearest points exceeds the cloud's mean of that distance by `std_ratio` deviations.

    Points with fewer than `neighbours` others within `radius` are dropped outright (the bound
    also keeps the k-d tree search short).
    """
    if len(points) <= neighbours:
        return points
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    dist: np.ndarray = tree.query(
        points, k=neighbours + 1, distance_upper_bound=radius, workers=-1
    )[0]
    kept: np.ndarray = points[_inliers(dist[:, 1:], std_ratio)]
    return kept


def organised_inliers(
    points: np.ndarray,
    valid: np.ndarray,
    neighbours: int,
    std_ratio: float,
    radius: float = np.inf,
    window: int = 5,
) -> np.ndarray:
    """`valid` (H, W) less the outliers of an organised cloud `points` (H, W, 3), by the test
    of `remove_outliers`, with each pixel's nearest points sought among the valid pixels of
    its `window` x `window` neighbourhood instead of a k-d tree: on a depth camera's pixel grid
    the nearest points of a surface point are its neighbouring pixels.
    """
    h, w = valid.shape
    r = window // 2
    if valid.sum() <= neighbours or window**2 - 1 < neighbours:
        return valid.copy()
    grid = np.full((h + 2 * r, w + 2 * r, 3), np.nan, np.float32)
    grid[r : r + h, r : r + w] = np.where(valid[..., None], points, np.nan)
    x, y, z = (grid[..., i] for i in range(3))
    cx, cy, cz = (c[r : r + h, r : r + w] for c in (x, y, z))
    squared = [
        (x[dv : dv + h, du : du + w] - cx) ** 2
        + (y[dv : dv + h, du : du + w] - cy) ** 2
        + (z[dv : dv + h, du : du + w] - cz) ** 2
        for dv in range(window)
        for du in range(window)
        if (dv, du) != (r, r)
    ]
    dist = np.sqrt(np.stack(squared, axis=-1)[valid])
    dist[~(dist <= radius)] = np.inf  # NaN: no valid pixel there
    nearest = np.partition(dist, neighbours - 1, axis=1)[:, :neighbours]
    keep = np.zeros_like(valid)
    keep[valid] = _inliers(nearest, std_ratio)
    return keep


def _inliers(dist: np.ndarray, std_ratio: float) -> np.ndarray:
    """The statistical test on each point's distances (N, k) to its k nearest (inf: none
    within the radius): all k found, and their mean within `std_ratio` deviations of the mean."""
    near = np.all(np.isfinite(dist), axis=1)
    mean = dist.mean(axis=1)
    keep: np.ndarray = near.copy()
    if near.any():
        keep &= mean <= mean[near].mean() + std_ratio * mean[near].std()
    return keep


class TableTracker:
    """The table plane from frame to frame: RANSAC once, then least squares from the last plane
    while it keeps its support (at least `keep` of the share of points it had when found)."""

    def __init__(self, threshold: float, trials: int, sample: int, seed: int, keep: float = 0.8):
        self.threshold = threshold
        self.trials, self.sample, self.seed = trials, sample, seed
        self.keep = keep
        self._plane: np.ndarray | None = None
        self._support = 0.0

    def update(self, points: np.ndarray) -> np.ndarray:
        """The plane of this cloud; PerceptionError if it has none."""
        if self._plane is not None and len(points):
            plane, inliers = refine_plane(points, self._plane, self.threshold)
            if inliers.mean() >= self.keep * self._support:
                self._plane = plane
                return plane
        try:
            plane, inliers = fit_table_plane(
                points, self.threshold, self.trials, self.sample, self.seed
            )
        except NoPlaneError as exc:
            raise PerceptionError(str(exc)) from None
        self._plane, self._support = plane, float(inliers.mean())
        return plane
