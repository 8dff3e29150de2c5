"""The table plane of a cloud in `base`: RANSAC (scikit-learn) for the dominant near-level plane,
refined by least squares on its inliers. Perception fits it to every fused cloud; the planner to
a bare cloud that comes without one, so both find the same plane.

A plane is (a, b, c, d), unit normal pointing up (+z of `base`): a x + b y + c z + d = 0.
"""

from __future__ import annotations

import numpy as np
import sklearn
from sklearn.linear_model import RANSACRegressor

#: Points within this distance (m) of the plane are its inliers.
THRESHOLD = 0.006
#: RANSAC's trials and the random subset (points) it fits.
TRIALS = 50
SAMPLE = 1000


class NoPlaneError(ValueError):
    """The cloud has no plane to fit (too few points, or no consensus set)."""


def fit_table_plane(
    points: np.ndarray,
    threshold: float = THRESHOLD,
    trials: int = TRIALS,
    sample: int = SAMPLE,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """The dominant near-horizontal plane of the points (N, 3) and its inlier mask (N,).

    Fits z = a' x + b' y + c' on a random subset of `sample` points, so it suits a table seen
    from above, not a wall; then `refine_plane` on all of them. NoPlaneError if there is none.
    """
    if len(points) < 3:
        raise NoPlaneError("too few points to fit a table plane")
    rng = np.random.default_rng(seed)
    subset = points[rng.choice(len(points), min(sample, len(points)), replace=False)]
    ransac = RANSACRegressor(
        residual_threshold=threshold, max_trials=trials, random_state=seed, min_samples=3
    )
    try:  # the inputs are checked finite already: skip scikit-learn's per-trial validation
        with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
            ransac.fit(subset[:, :2], subset[:, 2])
    except ValueError as exc:  # no consensus set found
        raise NoPlaneError(f"no table plane found: {exc}") from exc
    a, b = ransac.estimator_.coef_
    c = ransac.estimator_.intercept_
    normal = np.array([-a, -b, 1.0])
    return refine_plane(points, np.append(normal, -c) / np.linalg.norm(normal), threshold)


def refine_plane(
    points: np.ndarray, plane: np.ndarray, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares on the points within `threshold` of `plane` (the normal is their smallest
    singular vector, kept pointing up); returns the plane and its inlier mask."""
    inliers = np.abs(points @ plane[:3] + plane[3]) <= threshold
    support = points[inliers]
    if len(support) < 3:
        return plane, inliers
    centre = support.mean(axis=0)
    normal = np.linalg.svd(support - centre, full_matrices=False)[2][2]
    normal = normal if normal[2] > 0 else -normal
    refined = np.append(normal, -normal @ centre)
    return refined, np.abs(points @ refined[:3] + refined[3]) <= threshold
