"""Grasp-point training data from the simulator: the lift grasps tried, one labelled scene."""

from __future__ import annotations

import numpy as np

from stair_grasp.grasp_planner import image_points
from stair_grasp.lab import image_point_training


def test_lift_grasps_put_the_point_in_front_of_the_palm() -> None:
    point = np.array([0.6, 0.1, -0.05])
    grasps = list(image_point_training._lift_grasps(point, point - [-0.15, 0.0, 0.62]))
    assert len(grasps) == 18
    for T, preshape in grasps:
        R = T[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        local = R.T @ (point - T[:3, 3])
        assert np.allclose(local[:2], 0.0) and 0.0 < local[2] <= 0.05 and preshape in (0.35, 0.8)


def test_simulated_training_set_labels_pixels_by_lift_tests() -> None:
    X, y = image_point_training.simulated_training_set(1, per_view=8, seed=1)
    assert X.shape == (len(y), image_points.N_FEATURES) and 0 < len(y) <= 8
    assert y.dtype == bool and np.all(np.isfinite(X))
