"""common.voxels: one mean per occupied voxel, with its count; one key per voxel."""

from __future__ import annotations

import numpy as np

from stair_grasp.common.voxels import voxel_keys, voxel_means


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


def test_voxel_keys_group_and_order_points_as_their_voxel_index_rows_do() -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.4, -1.2, 0.0], [0.9, 0.3, 0.05], (5000, 3))
    cells = np.floor(points / 0.02).astype(np.int64)
    rows, first_row, of_row = np.unique(cells, axis=0, return_index=True, return_inverse=True)
    keys = voxel_keys(points, 0.02)
    _, first_key, of_key = np.unique(keys, return_index=True, return_inverse=True)
    assert len(rows) > 100
    np.testing.assert_array_equal(first_key, first_row)  # the same first point, in the same order
    np.testing.assert_array_equal(of_key.ravel(), of_row.ravel())
