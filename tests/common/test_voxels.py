"""common.voxels: one mean per occupied voxel, with its count."""

from __future__ import annotations

import numpy as np

from stair_grasp.common.voxels import voxel_means


def test_one_mean_per_voxel_with_its_count() -> None:
    pts = np.array(
        [[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.021, 0.0, 0.0], [-0.001, 0, 0]]
    )
    means, counts = voxel_means(pts, 0.01)
    assert len(means) == 3 and sorted(counts.tolist()) == [1, 1, 2]
    pair = np.flatnonzero(counts == 2)[0]
    np.testing.assert_allclose(means[pair], [0.002, 0.002, 0.002])
    assert counts.sum() == len(pts)


def test_an_empty_cloud_has_no_voxels() -> None:
    means, counts = voxel_means(np.zeros((0, 3)), 0.01)
    assert means.shape == (0, 3) and counts.shape == (0,)
