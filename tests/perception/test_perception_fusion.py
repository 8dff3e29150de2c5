"""Fusion steps and depth filters on synthetic data with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.imaging import register_depth
from stair_grasp.perception import fusion
from stair_grasp.perception.errors import PerceptionError
from stair_grasp.perception.geometry import (
    backproject,
    backproject_image,
    drop_depth_edges,
    transform,
)
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.perception.tof import filter_tof_depth

K = np.array([[200.0, 0.0, 49.5], [0.0, 200.0, 39.5], [0.0, 0.0, 1.0]])


def test_crop_keeps_the_box() -> None:
    pts = np.array([[0.5, 0.0, 0.0], [2.0, 0.0, 0.0], [0.5, 0.0, -1.0]])
    np.testing.assert_array_equal(fusion.crop(pts, (0, -1, -0.5), (1, 1, 0.5)), pts[:1])


def test_outlier_removal_drops_isolated_points() -> None:
    rng = np.random.default_rng(0)
    surface = np.column_stack(
        [rng.uniform(0, 0.2, 2000), rng.uniform(0, 0.2, 2000), np.zeros(2000)]
    )
    stray = np.array([[0.1, 0.1, 0.3], [0.5, 0.5, 0.5]])
    kept = fusion.remove_outliers(np.vstack([surface, stray]), 6, 2.0, radius=0.02)
    assert len(kept) >= 0.95 * len(surface)
    assert not np.any(kept[:, 2] > 0.1)


def test_organised_outlier_removal_is_the_k_d_tree_test_on_the_pixel_grid() -> None:
    rng = np.random.default_rng(3)
    depth = np.full((80, 100), 1.0, np.float32)
    depth[:, 50:] = 0.8  # a box face in front of the plane
    depth += rng.normal(0, 0.003, depth.shape).astype(np.float32)
    depth[20, 20] = 0.7  # a stray return in mid-air
    depth[60:, :] = 0.0  # no return
    depth[70, 70] = 1.0  # an isolated return
    depth[10, 30:40] = 0.0  # a gap
    grid = backproject_image(depth, K)
    valid = depth > 0
    keep = fusion.organised_inliers(grid, valid, 6, 2.0, radius=0.02)
    assert not keep[20, 20] and not keep[70, 70] and not keep[~valid].any()
    assert keep.sum() > 0.9 * valid.sum()
    # exactly the points the k-d tree test keeps
    kept_by_tree = {tuple(p) for p in fusion.remove_outliers(grid[valid], 6, 2.0, radius=0.02)}
    assert [tuple(p) in kept_by_tree for p in grid[valid]] == list(keep[valid])


def test_backproject_transform_and_register_round_trip() -> None:
    depth = np.zeros((80, 100), np.float32)
    depth[20:60, 30:70] = 1.25
    T = np.eye(4)
    T[:3, 3] = (0.1, -0.2, 0.3)
    pts = transform(backproject(depth, K), T)
    assert len(pts) == 40 * 40
    back = register_depth(pts, K, T, depth.shape, splat=0)
    np.testing.assert_allclose(back, depth, atol=1e-6)
    # a nearer point wins its pixel
    near = transform(np.array([[0.5 / 200 * 0.5, 0.5 / 200 * 0.5, 0.5]]), T)  # pixel (50, 40)
    both = register_depth(np.vstack([pts, near]), K, T, depth.shape, splat=0)
    assert both[40, 50] == pytest.approx(0.5)


def _step_depth() -> np.ndarray:
    """A plane at 1.0 m with a box face at 0.8 m, a flying pixel between them at the edge."""
    depth = np.full((80, 100), 1.0, np.float32)
    depth[:, 50:] = 0.8
    depth[40, 49] = 0.9  # a pixel that saw both surfaces
    return depth


def test_flying_pixels_and_both_edge_sides_are_dropped_but_slopes_kept() -> None:
    depth = _step_depth()
    out = drop_depth_edges(depth, 200.0, np.radians(10.0))
    assert out[40, 49] == 0 and out[40, 50] == 0  # veil pixels and the edge
    assert np.all(out[:, :48] == 1.0) and np.all(out[:, 51:] == 0.8)
    # a plane at 60 degrees to the rays steps ~8.7 mm per pixel at 1 m: kept
    slope = 1.0 + np.arange(100, dtype=np.float32)[None, :].repeat(80, 0) * (
        np.tan(np.radians(60)) / 200
    )
    assert np.all(drop_depth_edges(slope, 200.0, np.radians(10.0))[:, 1:-1] > 0)


def test_tof_filter_drops_weak_returns_and_non_finite_depth() -> None:
    s = PerceptionSettings()
    depth = np.full((80, 100), 1.0, np.float32)
    amp = np.full(depth.shape, 0.5, np.float32)
    amp[10:20, 10:20] = 0.01  # a dark patch
    depth[30, 30] = np.nan
    depth[50, 50] = s.tof_max_depth + 1
    out = filter_tof_depth(depth, amp, 200.0, s)
    assert np.all(out[10:20, 10:20] == 0) and out[30, 30] == 0 and out[50, 50] == 0
    assert (out > 0).mean() > 0.95
    assert np.all(np.isfinite(out))


def test_the_table_tracker_follows_the_plane_and_refits_when_it_is_gone() -> None:
    rng = np.random.default_rng(2)

    def table(z: float, n: int = 3000) -> np.ndarray:
        xy = rng.uniform([0.3, -0.5], [1.0, 0.5], (n, 2))
        return np.column_stack([xy, np.full(n, z) + rng.normal(0, 0.001, n)])

    tracker = fusion.TableTracker(0.006, 50, 1000, 0)
    first = tracker.update(table(-0.10))
    assert -first[3] == pytest.approx(-0.10, abs=0.001)
    assert -tracker.update(table(-0.098))[3] == pytest.approx(-0.098, abs=0.001)  # tracked
    assert -tracker.update(table(0.05))[3] == pytest.approx(0.05, abs=0.001)  # lost: RANSAC
    with pytest.raises(PerceptionError):
        fusion.TableTracker(0.006, 50, 1000, 0).update(np.zeros((2, 3)))
