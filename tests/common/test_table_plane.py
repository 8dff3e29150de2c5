"""The table plane both perception and the planner fit (common/table_plane.py)."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.table_plane import NoPlaneError, fit_table_plane


def test_table_plane_is_found_among_objects_and_outliers() -> None:
    rng = np.random.default_rng(1)
    n = 4000
    xy = rng.uniform([0.3, -0.5], [1.0, 0.5], (n, 2))
    tilt = np.radians(3.0)
    z = -0.1 + np.tan(tilt) * (xy[:, 0] - 0.6) + rng.normal(0, 0.002, n)
    objects = rng.uniform([0.4, -0.3, -0.1], [0.75, 0.3, 0.1], (2500, 3))
    pts = np.vstack([np.column_stack([xy, z]), objects])
    plane, inliers = fit_table_plane(pts, 0.006, 100, 1500)
    assert np.linalg.norm(plane[:3]) == pytest.approx(1.0)
    assert plane[2] > 0
    assert np.degrees(np.arccos(plane[2])) == pytest.approx(3.0, abs=0.2)
    assert -(plane[3] + plane[0] * 0.6) / plane[2] == pytest.approx(-0.1, abs=0.002)
    assert inliers[:n].mean() > 0.9 and inliers[n:].mean() < 0.1
    with pytest.raises(NoPlaneError):
        fit_table_plane(pts[:2], 0.006, 10, 10)
